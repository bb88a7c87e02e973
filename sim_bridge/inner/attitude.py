"""The vehicle's inner loop (DESIGN 3.3, 5.3): attitude CFO-MCPCC, IESO-MCPCC, or a
PX4-style attitude P + rate PID, followed by the mixer.

It receives what PX4 receives offboard — an attitude quaternion, optional body rates and
a normalised thrust — and runs at its own rate on the vehicle's attitude and rates. The
MCPCC variants compile the control library's kernels (HOD3, CFO3/IESO, eq. 40), so the
sim runs the same equations as :class:`groundctl.control.attitude.AttitudeMCPCC`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from groundctl.control.attitude import AttitudeMCPCC, AttitudeMCPCCConfig
from groundctl.control.differentiators import hod3_update
from groundctl.control.filters import lowpass2p_coefficients, lowpass2p_rest, lowpass2p_step
from groundctl.control.jit import compiled
from groundctl.control.laws import mcpcc_second_order
from groundctl.control.observers import (
    CFO3,
    IESO,
    OnRate,
    cfo3_estimate,
    cfo3_update,
    ieso_estimate,
    ieso_update,
)
from groundctl.control.rotations import (
    euler_from_quat,
    quat_conjugate,
    quat_multiply,
    rotation_from_quat,
)
from groundctl.control.types import ConfigError, Vec
from labspec.vehicle import Vehicle
from sim_bridge.inner.mixer import MIX_SIGNS, mix

KINDS = {"cfo": 0, "ieso": 1, "px4": 2}
PAPER_HORIZONTAL_RATIO = 0.456 / 0.163
"""Table 4: the other methods' roll/pitch power coefficients over CFO-MCPCC's (2.79)."""

_hod3 = compiled(hod3_update)
_cfo3_estimate, _cfo3_update = compiled(cfo3_estimate), compiled(cfo3_update)
_ieso_estimate, _ieso_update = compiled(ieso_estimate), compiled(ieso_update)
_law = compiled(mcpcc_second_order)
_euler = compiled(euler_from_quat)
_lowpass2p, _lowpass2p_rest = compiled(lowpass2p_step), compiled(lowpass2p_rest)
_mix = compiled(mix)


@dataclass(frozen=True)
class PX4AttitudeGains:
    """PX4 main's mc_att_control / mc_rate_control defaults (August 2025)."""

    attitude_p: tuple[float, float, float] = (4.0, 4.0, 2.8)
    """MC_ROLL_P, MC_PITCH_P, MC_YAW_P."""
    yaw_weight: float = 0.4
    """MC_YAW_WEIGHT."""
    rate_p: tuple[float, float, float] = (0.15, 0.15, 0.2)
    rate_i: tuple[float, float, float] = (0.2, 0.2, 0.1)
    rate_d: tuple[float, float, float] = (0.003, 0.003, 0.0)
    integral_limit: tuple[float, float, float] = (0.3, 0.3, 0.3)
    """MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM."""
    max_rate_deg: tuple[float, float, float] = (220.0, 220.0, 200.0)
    """MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX."""
    gyro_cutoff_hz: float = 40.0
    """IMU_GYRO_CUTOFF: PX4's second-order low-pass on the rates the loop sees."""
    d_cutoff_hz: float = 20.0
    """IMU_DGYRO_CUTOFF: the same filter on the angular acceleration of the D term."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            per_axis = isinstance(value, tuple)
            if (per_axis and len(values) != 3) or not all(
                math.isfinite(v) and v >= 0.0 for v in values
            ):
                raise ConfigError(
                    f"PX4 inner loop {f.name} must be finite and >= 0"
                    f"{' (roll, pitch, yaw)' if per_axis else ''}, got {value!r}"
                )


@dataclass(frozen=True)
class InnerLoopConfig:
    """Which inner loop, at what rate, and the mixer's power coefficients.

    ``power``: ``"exact"`` (each channel physically exact for the vehicle — for the
    standard vehicle this is Table 4's CFO column), ``"paper"`` (Table 4 by method:
    exact for CFO-MCPCC, roll/pitch × 2.79 for the others), or four numbers
    ``(ε_T, ε_τx, ε_τy, ε_τz)``.
    """

    kind: str = "cfo"
    rate_hz: float = 500.0
    mcpcc: AttitudeMCPCCConfig = field(default_factory=AttitudeMCPCCConfig)
    px4: PX4AttitudeGains = field(default_factory=PX4AttitudeGains)
    power: str | tuple[float, float, float, float] = "paper"
    compensate: bool = True
    """MCPCC only: subtract ``f̂`` in eq. (40). ``False`` keeps the observer running
    (and logged) but flies the bare error feedback, to show what ``f̂`` buys."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"inner loop must be one of {sorted(KINDS)}, got {self.kind!r}")
        if not (math.isfinite(self.rate_hz) and 50.0 <= self.rate_hz <= 2000.0):
            raise ConfigError(f"inner loop rate must be 50..2000 Hz, got {self.rate_hz!r}")
        if isinstance(self.power, str):
            if self.power not in ("exact", "paper"):
                raise ConfigError(
                    f"power must be 'exact', 'paper' or 4 numbers, got {self.power!r}"
                )
        elif len(self.power) != 4 or not all(math.isfinite(p) and p > 0 for p in self.power):
            raise ConfigError(f"power coefficients must be 4 numbers > 0, got {self.power!r}")

    def power_coefficients(self, vehicle: Vehicle) -> tuple[float, float, float, float]:
        """``(ε_T, ε_τx, ε_τy, ε_τz)`` for ``vehicle``."""
        if not isinstance(self.power, str):
            return self.power
        exact = vehicle.exact_power_coefficients()
        if self.power == "exact" or self.kind in ("cfo", "px4"):
            return exact
        r = PAPER_HORIZONTAL_RATIO
        return exact[0], exact[1] * r, exact[2] * r, exact[3]


# Layout of the gains vector and the state vector the kernel works on.
G_K1, G_K2, G_H, G_OBS, G_B, G_POWER, G_TMAX = 0, 3, 6, 15, 24, 27, 31
G_ATT_P, G_YAW_W, G_RATE_P, G_RATE_I, G_RATE_D, G_INT_LIM, G_MAX_RATE = 32, 35, 36, 39, 42, 45, 48
G_GYRO_LPF, G_D_LPF, G_PX4_SCALE, G_KIND, G_COMPENSATE, GAINS_SIZE = 51, 56, 61, 64, 65, 66
S_ANGLES, S_HOD, S_OBS, S_INT, S_PREV_RATE, S_PREV_EULER_RATE = 0, 3, 12, 21, 24, 27
S_PREV_ACCEL, S_READY, S_GYRO_LPF, S_D_LPF, STATE_SIZE = 30, 33, 34, 40, 46
# One row of inner-loop internals per step.
R_EULER, R_EULER_REF, R_TORQUE, R_F_HAT, R_F_TRUE, R_FLAGS, ROW_SIZE = 0, 3, 6, 9, 12, 15, 16


def inner_gains(config: InnerLoopConfig, vehicle: Vehicle) -> Vec:
    """The gains vector for ``config`` on ``vehicle`` (validated for the loop's rate)."""
    dt = 1.0 / config.rate_hz
    g = np.zeros(GAINS_SIZE)
    g[G_KIND] = KINDS[config.kind]
    g[G_COMPENSATE] = 1.0 if config.compensate else 0.0
    if config.kind != "px4":
        # The library's controller validates the poles against this rate; take its gains.
        mcpcc = replace(config.mcpcc, observer=config.kind)
        reference = AttitudeMCPCC(mcpcc, np.asarray(vehicle.inertia), dt)
        g[G_K1 : G_K1 + 3] = reference.k1
        g[G_K2 : G_K2 + 3] = reference.k2
        hod = reference.hod
        g[G_H : G_H + 9] = np.concatenate([hod.h1, hod.h2, hod.h3])
        obs = reference.observer
        if isinstance(obs, CFO3):
            gains = (obs.l1, obs.l2, obs.lam)
        else:
            assert isinstance(obs, OnRate) and isinstance(obs.observer, IESO)
            ieso = obs.observer
            gains = (ieso.le1, ieso.le2, ieso.le3)
        g[G_OBS : G_OBS + 9] = np.concatenate([np.broadcast_to(v, 3) for v in gains])
    g[G_B : G_B + 3] = 1.0 / np.asarray(vehicle.inertia)
    g[G_POWER : G_POWER + 4] = config.power_coefficients(vehicle)
    g[G_TMAX] = vehicle.max_thrust
    px4 = config.px4
    att_p = np.array(px4.attitude_p)
    w = min(max(px4.yaw_weight, 0.0), 1.0)
    if w > 1e-4:
        att_p[2] /= w
    g[G_ATT_P : G_ATT_P + 3] = att_p
    g[G_YAW_W] = w
    g[G_RATE_P : G_RATE_P + 3] = px4.rate_p
    g[G_RATE_I : G_RATE_I + 3] = px4.rate_i
    g[G_RATE_D : G_RATE_D + 3] = px4.rate_d
    g[G_INT_LIM : G_INT_LIM + 3] = px4.integral_limit
    g[G_MAX_RATE : G_MAX_RATE + 3] = np.radians(px4.max_rate_deg)
    g[G_GYRO_LPF : G_GYRO_LPF + 5] = lowpass2p_coefficients(config.rate_hz, px4.gyro_cutoff_hz)
    g[G_D_LPF : G_D_LPF + 5] = lowpass2p_coefficients(config.rate_hz, px4.d_cutoff_hz)
    # PX4's normalised allocation for a quad X: ±1/√2 per motor for unit roll/pitch,
    # ±1 for unit yaw; in physical torque that is 4·a·T_m/√2 and 4·κ·T_m.
    tm = vehicle.motor_max_thrust
    a = vehicle.arm_length / math.sqrt(2)
    g[G_PX4_SCALE : G_PX4_SCALE + 3] = [
        4 * a * tm / math.sqrt(2),
        4 * a * tm / math.sqrt(2),
        4 * vehicle.yaw_moment_ratio * tm,
    ]
    return g


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


_wrap_c = compiled(_wrap)


def _quat_between(src: Vec, dst: Vec) -> Vec:
    """Shortest rotation taking ``src`` to ``dst`` (PX4's ``Quatf(v1, v2)``)."""
    cr = np.array(
        [
            src[1] * dst[2] - src[2] * dst[1],
            src[2] * dst[0] - src[0] * dst[2],
            src[0] * dst[1] - src[1] * dst[0],
        ]
    )
    dot = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    q = np.empty(4)
    if math.sqrt(cr[0] ** 2 + cr[1] ** 2 + cr[2] ** 2) < 1e-5 and dot < 0:
        q[0], q[1], q[2], q[3] = 0.0, 1.0, 0.0, 0.0  # opposite: any perpendicular axis
        return q
    q[0] = dot + 1.0  # both unit vectors
    q[1], q[2], q[3] = cr[0], cr[1], cr[2]
    return q / math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)


_qmul_c, _qconj_c = compiled(quat_multiply), compiled(quat_conjugate)
_rotation = compiled(rotation_from_quat)
_quat_between_c = compiled(_quat_between)


def px4_rate_setpoint(g: Vec, q: Vec, qd: Vec) -> Vec:
    """PX4's AttitudeControl::update without the reference model (MC_REF_FF off): tilt
    first, yaw weighted by MC_YAW_WEIGHT, P on the quaternion error, rate limits."""
    e_z = _rotation(q)[:, 2]
    e_z_d = _rotation(qd)[:, 2]
    qd_red = _qmul_c(_quat_between_c(e_z, e_z_d), q)
    dyaw = _qmul_c(_qconj_c(qd_red), qd)
    if dyaw[0] < 0.0:
        dyaw = -dyaw
    w = g[G_YAW_W]
    half = math.acos(min(max(dyaw[0], -1.0), 1.0))
    sign = 1.0 if dyaw[3] >= 0.0 else -1.0
    target = _qmul_c(qd_red, np.array([math.cos(w * half), 0.0, 0.0, sign * math.sin(w * half)]))
    qe = _qmul_c(_qconj_c(q), target)
    if qe[0] < 0.0:
        qe = -qe
    rate = np.empty(3)
    for i in range(3):
        limit = g[G_MAX_RATE + i]
        rate[i] = min(max(2.0 * qe[1 + i] * g[G_ATT_P + i], -limit), limit)
    return rate


_px4_rate_setpoint = compiled(px4_rate_setpoint)


def euler_rates(quat: Vec, p: float, q: float, r: float) -> tuple[Vec, Vec]:
    """Roll, pitch, yaw and their rates from an attitude and body rates."""
    phi, theta, psi = _euler(quat)
    sp, cp = math.sin(phi), math.cos(phi)
    ct = max(math.cos(theta), 1e-6)
    rates = np.array(
        [p + (q * sp + r * cp) * math.sin(theta) / ct, q * cp - r * sp, (q * sp + r * cp) / ct]
    )
    return np.array([phi, theta, psi]), rates


_euler_rates = compiled(euler_rates)


def inner_step(
    g: Vec,
    s: Vec,
    x: Vec,
    sensed: Vec,
    q_d: Vec,
    thrust: float,
    rate_ff: Vec,
    dt: float,
    landed: bool,
    throttle: Vec,
    row: Vec,
) -> None:
    """One inner-loop step: motor throttles into ``throttle``, internals into ``row``.
    The loop flies on ``sensed`` (quaternion, body rates: what it measures, see
    :mod:`sim_bridge.inner.sensors`); ``f_true`` comes from the true state ``x``. ``s`` is
    the loop's state; it restarts while landed. ``rate_ff`` (body rates) feeds forward
    into the PX4 loop's rate setpoint; the MCPCC loops take their rate reference from HOD3."""
    quat = sensed[0:4]
    gyro = sensed[4:7]
    measured, euler_rate = _euler_rates(quat, gyro[0], gyro[1], gyro[2])
    _, true_rate = _euler_rates(x[6:10], x[10], x[11], x[12])
    fresh = s[S_READY] == 0.0 or landed
    if fresh:
        s[:] = 0.0
        for j in range(3):
            s[S_ANGLES + j] = measured[j]
            s[S_HOD + j] = measured[j]
            s[S_OBS + j] = measured[j] if g[G_KIND] == 0 else euler_rate[j]
            s[S_PREV_RATE + j] = gyro[j]
            s[S_PREV_EULER_RATE + j] = true_rate[j]
            rest = _lowpass2p_rest(gyro[j], g[G_GYRO_LPF + 3], g[G_GYRO_LPF + 4])
            s[S_GYRO_LPF + 2 * j] = s[S_GYRO_LPF + 2 * j + 1] = rest
        s[S_READY] = 1.0
    else:
        for j in range(3):
            s[S_ANGLES + j] += _wrap_c(measured[j] - s[S_ANGLES + j])
    kind = int(g[G_KIND])
    channels = np.empty(4)
    channels[0] = thrust * g[G_TMAX]
    if kind < 2:
        sp_roll, sp_pitch, sp_yaw = _euler(q_d)
        command = np.array([sp_roll, sp_pitch, sp_yaw])
        for j in range(3):
            a = s[S_ANGLES + j]
            cmd = a + _wrap_c(command[j] - a)
            h = S_HOD + j
            value, rate, accel, s[h], s[h + 3], s[h + 6] = _hod3(
                s[h], s[h + 3], s[h + 6], g[G_H + j], g[G_H + 3 + j], g[G_H + 6 + j], dt, cmd
            )
            o = S_OBS + j
            if kind == 0:
                f_hat = _cfo3_estimate(
                    s[o], s[o + 3], s[o + 6], g[G_OBS + j], g[G_OBS + 3 + j], a, euler_rate[j]
                )
            else:
                f_hat = _ieso_estimate(s[o + 3], s[o + 6], g[G_OBS + 3 + j], g[G_OBS + 6 + j])
            channels[1 + j] = _law(
                g[G_K1 + j],
                g[G_K2 + j],
                value - a,
                rate - euler_rate[j],
                accel,
                f_hat * g[G_COMPENSATE],
                g[G_B + j],
            )
            row[R_EULER_REF + j] = value
            row[R_F_HAT + j] = f_hat
    else:
        rate_sp = _px4_rate_setpoint(g, quat, q_d)
        for j in range(3):
            # PX4's VehicleAngularVelocity: the rates low-passed at IMU_GYRO_CUTOFF, the
            # raw rates' derivative low-passed at IMU_DGYRO_CUTOFF for the D term
            k, m = S_GYRO_LPF + 2 * j, S_D_LPF + 2 * j
            rate, s[k], s[k + 1] = _lowpass2p(
                gyro[j], s[k], s[k + 1], g[G_GYRO_LPF], g[G_GYRO_LPF + 1],
                g[G_GYRO_LPF + 2], g[G_GYRO_LPF + 3], g[G_GYRO_LPF + 4],
            )  # fmt: skip
            raw = (gyro[j] - s[S_PREV_RATE + j]) / dt
            s[S_PREV_RATE + j] = gyro[j]
            accel, s[m], s[m + 1] = _lowpass2p(
                raw, s[m], s[m + 1], g[G_D_LPF], g[G_D_LPF + 1], g[G_D_LPF + 2],
                g[G_D_LPF + 3], g[G_D_LPF + 4],
            )  # fmt: skip
            target = rate_sp[j] + rate_ff[j]
            error = target - rate
            u = g[G_RATE_P + j] * error + s[S_INT + j] - g[G_RATE_D + j] * accel
            u = min(max(u, -1.0), 1.0)
            saturated = abs(u) >= 1.0 and u * error > 0
            if not saturated and not landed:
                factor = max(0.0, 1.0 - (error / math.radians(400.0)) ** 2)
                limit = g[G_INT_LIM + j]
                integral = s[S_INT + j] + factor * g[G_RATE_I + j] * error * dt
                s[S_INT + j] = min(max(integral, -limit), limit)
            channels[1 + j] = u * g[G_PX4_SCALE + j]
            row[R_EULER_REF + j] = target
            row[R_F_HAT + j] = math.nan
    applied = np.empty(4)
    flags = _mix(channels, g[G_POWER : G_POWER + 4], MIX_SIGNS, throttle, applied)
    for j in range(3):
        known = g[G_B + j] * applied[1 + j]
        o = S_OBS + j
        if kind == 0:
            s[o], s[o + 3], s[o + 6] = _cfo3_update(
                s[o],
                s[o + 3],
                s[o + 6],
                g[G_OBS + j],
                g[G_OBS + 3 + j],
                g[G_OBS + 6 + j],
                dt,
                s[S_ANGLES + j],
                euler_rate[j],
                known,
            )
        elif kind == 1:
            s[o], s[o + 3], s[o + 6] = _ieso_update(
                s[o],
                s[o + 3],
                s[o + 6],
                g[G_OBS + j],
                g[G_OBS + 3 + j],
                g[G_OBS + 6 + j],
                dt,
                euler_rate[j],
                known,
            )
        # true lumped disturbance of eq. (7) over the step that just ended, from the truth
        row[R_F_TRUE + j] = (
            math.nan
            if fresh
            else (true_rate[j] - s[S_PREV_EULER_RATE + j]) / dt - s[S_PREV_ACCEL + j]
        )
        s[S_PREV_EULER_RATE + j] = true_rate[j]
        s[S_PREV_ACCEL + j] = known
        row[R_EULER + j] = s[S_ANGLES + j]
        row[R_TORQUE + j] = applied[1 + j]
    row[R_FLAGS] = flags


inner_step_compiled = compiled(inner_step)
"""Compiled :func:`inner_step`."""
