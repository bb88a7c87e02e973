"""PX4's multicopter position controller, as the baseline a user would otherwise fly.

A port of PX4's ``PositionControl`` (mc_pos_control): position P with the velocity
feed-forward limited behind the position term (``constrainXY``) → velocity PID giving an
acceleration setpoint → thrust vector scaled by the hover thrust, tilt-limited
(``limitTilt``), vertical priority with a horizontal margin (``MPC_THR_XY_MARG``) →
attitude at the commanded yaw (``bodyzToAttitude``). Anti-windup as PX4: the vertical
integrator freezes at the thrust limits and is bounded by g; the horizontal one uses
tracking anti-windup (Rundqwist 1990) with gain ``2/MPC_XY_VEL_P_ACC``. Defaults are PX4's
(main, August 2025). PX4 reads ``vel_dot`` from its estimator; here it is the measured
velocity differentiated and low-passed at ``vel_deriv_cutoff_hz``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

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
    Vec,
    VehicleState,
)


@dataclass(frozen=True)
class PX4PIDConfig:
    """PX4 parameter defaults (names in the field docs)."""

    xy_p: float = 0.95
    """MPC_XY_P"""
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
    hover_thrust: float | None = None
    """MPC_THR_HOVER; None uses the vehicle's ``m g / T_max``, which PX4's hover-thrust
    estimator (MPC_USE_HTE = 1, the default) converges to."""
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
        if self.hover_thrust is not None and not (0.0 < self.hover_thrust < 1.0):
            raise ConfigError(f"PX4-PID hover_thrust must be in (0, 1), got {self.hover_thrust!r}")


def constrain_xy(first: Vec, second: Vec, limit: float) -> Vec:
    """PX4 ``ControlMath::constrainXY``: ``first + s·second`` with the largest
    ``s ∈ [0, 1]`` that keeps the norm ≤ ``limit``; ``first`` alone is scaled to the limit."""
    total = first + second
    if float(np.hypot(*total)) <= limit:
        return total
    if float(np.hypot(*first)) >= limit:
        return first / float(np.hypot(*first)) * limit
    # |first + s·second| = limit, s ∈ (0, 1)
    a = float(second @ second)
    b = 2.0 * float(first @ second)
    c = float(first @ first) - limit * limit
    s = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return first + s * second


class PX4PIDPositionController:
    """PX4's cascaded position → velocity PID → thrust vector → attitude."""

    def __init__(self, config: PX4PIDConfig, model: KnownModel, dt: float) -> None:
        self.config = config
        self.model = model
        self.g = model.gravity
        self.hover = model.hover_thrust if config.hover_thrust is None else config.hover_thrust
        self.pos_p = np.array([config.xy_p, config.xy_p, config.z_p])
        self.vel_p = np.array([config.xy_vel_p, config.xy_vel_p, config.z_vel_p])
        self.vel_i = np.array([config.xy_vel_i, config.xy_vel_i, config.z_vel_i])
        self.vel_d = np.array([config.xy_vel_d, config.xy_vel_d, config.z_vel_d])
        self.vel_int = np.zeros(3)
        self.vel_dot = np.zeros(3)
        self.prev_velocity = np.zeros(3)
        self.f_hat = np.full(3, np.nan)

    def reset(self, state: VehicleState, reference: Reference) -> None:
        self.vel_int = np.zeros(3)
        self.vel_dot = np.zeros(3)
        self.prev_velocity = state.velocity.copy()

    def _velocity_setpoint(self, state: VehicleState, reference: Reference) -> Vec:
        cfg = self.config
        from_position = (reference.position - state.position) * self.pos_p
        vel_sp = np.empty(3)
        vel_sp[:2] = constrain_xy(from_position[:2], reference.velocity[:2], cfg.xy_vel_max)
        vel_sp[2] = min(
            max(from_position[2] + reference.velocity[2], -cfg.z_vel_max_up), cfg.z_vel_max_down
        )
        return vel_sp

    def step(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        cfg, lim, g, hover = self.config, self.config.limits, self.g, self.hover
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * cfg.vel_deriv_cutoff_hz))
        raw_dot = (state.velocity - self.prev_velocity) / dt
        self.vel_dot = self.vel_dot + alpha * (raw_dot - self.vel_dot)
        self.prev_velocity = state.velocity.copy()

        vel_sp = self._velocity_setpoint(state, reference)
        vel_error = vel_sp - state.velocity
        acc_sp = reference.acceleration + vel_error * self.vel_p + self.vel_int
        acc_sp = acc_sp - self.vel_dot * self.vel_d

        # _accelerationControl: body z from the horizontal acceleration, hover-scaled thrust.
        body_z = np.array([-acc_sp[0], -acc_sp[1], g])
        body_z = body_z / float(np.linalg.norm(body_z))
        horizontal, tilt_limited = limit_tilt(body_z[:2], lim.max_tilt)
        body_z = np.array(
            [
                horizontal[0],
                horizontal[1],
                math.sqrt(max(0.0, 1.0 - float(horizontal @ horizontal))),
            ]
        )
        collective = (acc_sp[2] * (hover / g) - hover) / body_z[2]
        thrust_limited = collective > -lim.thrust_min
        collective = min(collective, -lim.thrust_min)
        thr_sp = body_z * collective

        # Integrator anti-windup in vertical direction.
        if (thr_sp[2] >= -lim.thrust_min and vel_error[2] >= 0.0) or (
            thr_sp[2] <= -lim.thrust_max and vel_error[2] <= 0.0
        ):
            vel_error[2] = 0.0
        # Vertical priority with a horizontal margin, then saturate the horizontal part.
        xy_norm = float(np.hypot(thr_sp[0], thr_sp[1]))
        allocated_xy = min(xy_norm, cfg.thr_xy_margin)
        z_max = math.sqrt(lim.thrust_max**2 - allocated_xy**2)
        if thr_sp[2] < -z_max:
            thr_sp[2], thrust_limited = -z_max, True
        xy_max = math.sqrt(max(0.0, lim.thrust_max**2 - thr_sp[2] ** 2))
        if xy_norm > xy_max:
            thr_sp[:2] = thr_sp[:2] / xy_norm * xy_max
            thrust_limited = True
        # Tracking anti-windup for the horizontal integrator.
        produced_xy = thr_sp[:2] * (g / hover)
        limited_xy = (
            produced_xy if acc_sp[:2] @ acc_sp[:2] > produced_xy @ produced_xy else acc_sp[:2]
        )
        vel_error[:2] -= (2.0 / cfg.xy_vel_p) * (acc_sp[:2] - limited_xy)
        self.vel_int = self.vel_int + vel_error * self.vel_i * dt
        self.vel_int[2] = min(abs(self.vel_int[2]), g) * math.copysign(1.0, self.vel_int[2])

        # thrustToAttitude / bodyzToAttitude.
        magnitude = float(np.linalg.norm(thr_sp))
        axis = -thr_sp / magnitude
        roll, pitch = attitude_from_body_z(float(axis[0]), float(axis[1]), reference.yaw)
        setpoint = AttitudeThrustSetpoint(
            roll, pitch, reference.yaw, magnitude, tilt_limited, bool(thrust_limited)
        )
        internals = OuterLoopInternals(self.f_hat, acc_sp, vel_sp, np.full(3, np.nan))
        return OuterLoopOutput(setpoint, internals)
