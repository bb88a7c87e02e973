"""PX4's multicopter position controller, as the baseline a user would otherwise fly.

A port of PX4's ``PositionControl`` (mc_pos_control): position P with the velocity
feed-forward limited behind the position term (``constrainXY``) → velocity PID giving an
acceleration setpoint → thrust vector scaled by the hover thrust, tilt-limited
(``limitTilt``), vertical priority with a horizontal margin (``MPC_THR_XY_MARG``) →
attitude at the commanded yaw (``bodyzToAttitude``). Anti-windup as PX4: the vertical
integrator freezes at the thrust limits and is bounded by g; the horizontal one uses
tracking anti-windup (Rundqwist 1990) with gain ``2/MPC_XY_VEL_P_ACC``. The hover thrust
comes from PX4's hover-thrust estimator (``MPC_USE_HTE = 1``, the default): without it the
horizontal anti-windup, which measures produced acceleration as ``thrust_xy·g/hover``,
leaves a steady offset whenever a vertical disturbance (lift, payload) moves the thrust
off hover. Defaults are PX4's (main, August 2025). PX4 reads ``vel_dot`` from its
estimator; here it is the measured velocity differentiated and low-passed at
``vel_deriv_cutoff_hz``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groundctl.control.outer import OuterLoop
from groundctl.control.poles import validate_poles
from groundctl.control.thrust import attitude_from_body_z, limit_tilt
from groundctl.control.types import (
    AttitudeThrustSetpoint,
    ConfigError,
    KnownModel,
    OuterLoopInternals,
    OuterLoopOutput,
    OutputLimits,
    Reference,
    VehicleState,
)


@dataclass(frozen=True)
class PX4PIDConfig:
    """PX4 parameter defaults (names in the field docs)."""

    xy_p: float = 0.95
    """MPC_XY_P"""
    reference_acceleration: bool = False
    """Feed the reference's ``a_d`` forward, as PX4 does when a trajectory setpoint
    carries one (a variant: ``px4-pid + a_d``). Off, it is given ``p_d`` and ``v_d``,
    as MCPCC is and as PX4 is from offboard position + velocity setpoints."""
    z_p: float = 1.0
    """MPC_Z_P"""
    xy_vel_p: float = 1.8
    """MPC_XY_VEL_P_ACC"""
    xy_vel_i: float = 0.4
    """MPC_XY_VEL_I_ACC"""
    xy_vel_d: float = 0.2
    """MPC_XY_VEL_D_ACC"""
    z_vel_p: float = 4.0
    """MPC_Z_VEL_P_ACC"""
    z_vel_i: float = 2.0
    """MPC_Z_VEL_I_ACC"""
    z_vel_d: float = 0.0
    """MPC_Z_VEL_D_ACC"""
    xy_vel_max: float = 12.0
    """MPC_XY_VEL_MAX (m/s)"""
    z_vel_max_up: float = 3.0
    """MPC_Z_VEL_MAX_UP (m/s)"""
    z_vel_max_down: float = 1.5
    """MPC_Z_VEL_MAX_DN (m/s)"""
    thr_xy_margin: float = 0.3
    """MPC_THR_XY_MARG"""
    hover_thrust: float = 0.5
    """MPC_THR_HOVER: the estimator's initial value."""
    hover_thrust_estimator: bool = True
    """MPC_USE_HTE"""
    hte_ht_noise: float = 0.0036
    """HTE_HT_NOISE: hover-thrust process noise (1/s)."""
    hte_ht_err_init: float = 0.1
    """HTE_HT_ERR_INIT: initial hover-thrust standard deviation."""
    hte_acc_gate: float = 3.0
    """HTE_ACC_GATE: innovation gate (standard deviations)."""
    hte_vxy_thr: float = 10.0
    """HTE_VXY_THR: no fusion above this horizontal speed (m/s)."""
    hte_vz_thr: float = 2.0
    """HTE_VZ_THR: no fusion above this vertical speed (m/s)."""
    vel_deriv_cutoff_hz: float = 5.0
    """Low-pass on the velocity derivative for the D term (Hz)."""
    limits: OutputLimits = field(default_factory=OutputLimits)

    def __post_init__(self) -> None:
        for name in (
            "xy_p",
            "z_p",
            "xy_vel_p",
            "z_vel_p",
            "xy_vel_max",
            "z_vel_max_up",
            "z_vel_max_down",
            "vel_deriv_cutoff_hz",
        ):
            validate_poles("PX4-PID", name, getattr(self, name))
        for name in ("xy_vel_i", "xy_vel_d", "z_vel_i", "z_vel_d", "thr_xy_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"PX4-PID {name} must be finite and >= 0, got {value!r}")
        if not (0.1 <= self.hover_thrust <= 0.9):
            raise ConfigError(
                f"PX4-PID hover_thrust must be in [0.1, 0.9], got {self.hover_thrust!r}"
            )
        for name in (
            "hte_ht_noise",
            "hte_ht_err_init",
            "hte_acc_gate",
            "hte_vxy_thr",
            "hte_vz_thr",
        ):
            validate_poles("PX4-PID", name, getattr(self, name))


class HoverThrustEKF:
    """PX4's ``ZeroOrderHoverThrustEkf``: one state, the hover thrust ``Th``, observed
    through vertical acceleration (up positive) ``a = g T/Th − g`` with ``T`` the
    normalised vertical thrust; the measurement noise is learnt from the residuals,
    innovations past the gate are rejected, and a long rejection streak bumps the state
    variance so a sudden change (payload) is re-learnt."""

    NOISE_LEARNING_TIME_CONSTANT = 2.0
    LPF_TIME_CONSTANT = 1.0

    def __init__(self, config: PX4PIDConfig, gravity: float) -> None:
        self.g = gravity
        self.hover = config.hover_thrust
        self.state_var = config.hte_ht_err_init**2
        self.process_var = config.hte_ht_noise**2
        self.gate = config.hte_acc_gate
        self.acc_var = 5.0
        self.residual_lpf = 0.0
        self.signed_test_ratio_lpf = 0.0

    def update(self, dt: float, acc_up: float, thrust_up: float) -> float:
        """Predict over ``dt`` and fuse one acceleration sample; returns the estimate."""
        self.state_var += self.process_var * dt * dt
        h_jac = -self.g * thrust_up / self.hover**2
        innov_var = max(h_jac * self.state_var * h_jac + self.acc_var, self.acc_var)
        innov = acc_up - (self.g * thrust_up / self.hover - self.g)
        gain = self.state_var * h_jac / innov_var
        test_ratio = innov * innov / (self.gate * self.gate * innov_var)
        residual = innov
        if test_ratio < 1.0:
            self.hover = min(max(self.hover + gain * innov, 0.1), 0.9)
            self.state_var = min(max((1.0 - gain * h_jac) * self.state_var, 1e-10), 1.0)
            residual = acc_up - (self.g * thrust_up / self.hover - self.g)
        elif abs(self.signed_test_ratio_lpf) > 0.2:
            self.state_var += 1e3 * self.process_var * dt
        alpha = dt / (self.LPF_TIME_CONSTANT + dt)
        self.residual_lpf = (1 - alpha) * self.residual_lpf + alpha * residual
        signed = min(max(math.copysign(test_ratio, innov), -1.0), 1.0)
        self.signed_test_ratio_lpf = (1 - alpha) * self.signed_test_ratio_lpf + alpha * signed
        alpha = dt / (self.NOISE_LEARNING_TIME_CONSTANT + dt)
        unbiased = residual - self.residual_lpf
        self.acc_var = min(
            max(
                (1 - alpha) * self.acc_var + alpha * (unbiased**2 + h_jac**2 * self.state_var), 1.0
            ),
            400.0,
        )
        return self.hover


def constrain_xy(
    first: tuple[float, float], second: tuple[float, float], limit: float
) -> tuple[float, float]:
    """PX4 ``ControlMath::constrainXY``: ``first + s·second`` with the largest
    ``s ∈ [0, 1]`` that keeps the norm ≤ ``limit``; ``first`` alone is scaled to the limit."""
    (fx, fy), (sx, sy) = first, second
    if math.hypot(fx + sx, fy + sy) <= limit:
        return fx + sx, fy + sy
    first_norm = math.hypot(fx, fy)
    if first_norm >= limit:
        return fx / first_norm * limit, fy / first_norm * limit
    # |first + s·second| = limit, s ∈ (0, 1)
    a = sx * sx + sy * sy
    b = 2.0 * (fx * sx + fy * sy)
    c = fx * fx + fy * fy - limit * limit
    k = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return fx + k * sx, fy + k * sy


class PX4PIDPositionController(OuterLoop):
    """PX4's cascaded position → velocity PID → thrust vector → attitude."""

    def __init__(self, config: PX4PIDConfig, model: KnownModel, dt: float) -> None:
        self.config = config
        self.model = model
        self.g = model.gravity
        self.hover = config.hover_thrust
        self.hte = HoverThrustEKF(config, model.gravity)
        self.vel_int = (0.0, 0.0, 0.0)
        self.vel_dot = (0.0, 0.0, 0.0)
        self.prev_velocity = (0.0, 0.0, 0.0)
        self.prev_thrust_up = 0.0
        self.acc_sp = (0.0, 0.0, 0.0)
        self.f_hat = np.full(3, np.nan)
        self.in_air = True
        """PX4's land detector (:meth:`land_detector`): the hover-thrust estimator only
        learns in the air (on the ground the thrust holds nothing up)."""

    def reset(self, state: VehicleState, reference: Reference) -> None:
        self.vel_int = (0.0, 0.0, 0.0)
        self.vel_dot = (0.0, 0.0, 0.0)
        vx, vy, vz = state.velocity.tolist()
        self.prev_velocity = (vx, vy, vz)
        self.prev_thrust_up = 0.0
        self.acc_sp = (0.0, 0.0, 0.0)
        self.hover = self.config.hover_thrust
        self.hte = HoverThrustEKF(self.config, self.g)

    def _update_hover_thrust(self, dt: float, vx: float, vy: float, vz: float) -> None:
        """Run the estimator (once a thrust has been commanded, below its speed gates) and
        hand the new hover thrust to the controller the way PX4's ``updateHoverThrust``
        does, shifting the vertical integrator so the thrust output does not jump.

        PX4 also gates the estimator on its land detector: :attr:`in_air`."""
        cfg = self.config
        commanded = self.prev_thrust_up > 0.0 and self.in_air
        slow = math.hypot(vx, vy) < cfg.hte_vxy_thr and abs(vz) < cfg.hte_vz_thr
        if not (cfg.hover_thrust_estimator and commanded and slow):
            return
        new = self.hte.update(dt, -self.vel_dot[2], self.prev_thrust_up)
        g, az = self.g, self.acc_sp[2]
        ix, iy, iz = self.vel_int
        self.vel_int = (ix, iy, iz + ((az - g) * self.hover / new + g - az))
        self.hover = new

    def land_detector(self, in_air: bool) -> None:
        self.in_air = in_air

    def command(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        """One tick on Python floats (the port's vectors are 3 numbers: numpy's per-call
        cost was most of a tick)."""
        cfg, lim, g = self.config, self.config.limits, self.g
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * cfg.vel_deriv_cutoff_hz))
        vx, vy, vz = state.velocity.tolist()
        (pvx, pvy, pvz), (dx, dy, dz) = self.prev_velocity, self.vel_dot
        dx += alpha * ((vx - pvx) / dt - dx)
        dy += alpha * ((vy - pvy) / dt - dy)
        dz += alpha * ((vz - pvz) / dt - dz)
        self.vel_dot, self.prev_velocity = (dx, dy, dz), (vx, vy, vz)
        self._update_hover_thrust(dt, vx, vy, vz)
        hover = self.hover

        # Position P, the velocity feed-forward limited behind it.
        (rx, ry, rz), (px, py, pz) = reference.position.tolist(), state.position.tolist()
        rvx, rvy, rvz = reference.velocity.tolist()
        fz = (rz - pz) * cfg.z_p
        sx, sy = constrain_xy(((rx - px) * cfg.xy_p, (ry - py) * cfg.xy_p), (rvx, rvy),
                              cfg.xy_vel_max)  # fmt: skip
        sz = min(max(fz + rvz, -cfg.z_vel_max_up), cfg.z_vel_max_down)
        ex, ey, ez = sx - vx, sy - vy, sz - vz
        fx, fy, fz = reference.acceleration.tolist() if cfg.reference_acceleration else (0.0,) * 3
        ix, iy, iz = self.vel_int
        ax = fx + ex * cfg.xy_vel_p + ix - dx * cfg.xy_vel_d
        ay = fy + ey * cfg.xy_vel_p + iy - dy * cfg.xy_vel_d
        az = fz + ez * cfg.z_vel_p + iz - dz * cfg.z_vel_d

        # _accelerationControl: body z from the horizontal acceleration, hover-scaled thrust.
        norm = math.sqrt(ax * ax + ay * ay + g * g)
        bx, by = -ax / norm, -ay / norm
        horizontal, tilt_limited = limit_tilt(np.array((bx, by)), lim.max_tilt)
        bx, by = horizontal.tolist()
        bz = math.sqrt(max(0.0, 1.0 - (bx * bx + by * by)))
        collective = (az * (hover / g) - hover) / bz
        thrust_limited = collective > -lim.thrust_min
        collective = min(collective, -lim.thrust_min)
        tx, ty, tz = bx * collective, by * collective, bz * collective

        # Integrator anti-windup in vertical direction.
        if (tz >= -lim.thrust_min and ez >= 0.0) or (tz <= -lim.thrust_max and ez <= 0.0):
            ez = 0.0
        # Vertical priority with a horizontal margin, then saturate the horizontal part.
        xy_norm = math.hypot(tx, ty)
        allocated_xy = min(xy_norm, cfg.thr_xy_margin)
        z_max = math.sqrt(lim.thrust_max**2 - allocated_xy**2)
        if tz < -z_max:
            tz, thrust_limited = -z_max, True
        xy_max = math.sqrt(max(0.0, lim.thrust_max**2 - tz**2))
        if xy_norm > xy_max:
            tx, ty = tx / xy_norm * xy_max, ty / xy_norm * xy_max
            thrust_limited = True
        # Tracking anti-windup for the horizontal integrator.
        lx, ly = tx * (g / hover), ty * (g / hover)
        if ax * ax + ay * ay <= lx * lx + ly * ly:
            lx, ly = ax, ay
        ex -= (2.0 / cfg.xy_vel_p) * (ax - lx)
        ey -= (2.0 / cfg.xy_vel_p) * (ay - ly)
        iz += ez * cfg.z_vel_i * dt
        self.vel_int = (ix + ex * cfg.xy_vel_i * dt, iy + ey * cfg.xy_vel_i * dt,
                        min(abs(iz), g) * math.copysign(1.0, iz))  # fmt: skip

        self.acc_sp = (ax, ay, az)
        self.prev_thrust_up = -tz
        # thrustToAttitude / bodyzToAttitude.
        magnitude = math.sqrt(tx * tx + ty * ty + tz * tz)
        roll, pitch = attitude_from_body_z(-tx / magnitude, -ty / magnitude, reference.yaw)
        setpoint = AttitudeThrustSetpoint(
            roll, pitch, reference.yaw, magnitude, tilt_limited, thrust_limited
        )
        internals = OuterLoopInternals(
            self.f_hat, np.array(self.acc_sp), np.array((sx, sy, sz)), np.full(3, np.nan)
        )
        return OuterLoopOutput(setpoint, internals)
