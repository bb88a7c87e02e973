"""From a desired thrust direction and magnitude to an attitude-thrust setpoint.

The body z axis (FRD, pointing down) expressed in NED is ``n = R e3``; its horizontal
components are the paper's virtual controls ``(u_x, u_y)`` of eq. (3). One tilt limit,
one Euler extraction and one thrust normalisation serve every outer-loop controller.
"""

from __future__ import annotations

import math

import numpy as np

from groundctl.control.rotations import rotation_from_quat
from groundctl.control.types import (
    AttitudeThrustSetpoint,
    ConfigError,
    KnownModel,
    OutputLimits,
    Vec,
)

OBSERVER_INPUTS = ("realised", "commanded")
"""What a disturbance observer is told the vehicle applied (DESIGN 3.2.4):

- ``realised``: eq. (3) on the *measured* attitude times the commanded thrust, the
  thrust direction the vehicle actually has (its own estimate of it, when known: the one
  its attitude loop regulates). The attitude loop's lag is then plant, not
  disturbance, and the observer leaves the velocity loop: its characteristic equation
  is ``s + k_v A(s)`` for an attitude loop ``A(s)``.
- ``commanded``: the virtual control computed this tick (after the clamps), the paper's
  literal eq. (20). Every lag of the attitude loop becomes "disturbance", and
  ``f̂ = z2 + l e`` feeds velocity back with gain ``l``: the velocity loop's
  high-frequency gain is ``k_v + l`` (``k_v + 4ω`` for CFO2), which a slow attitude
  loop cannot carry.
"""


def limit_tilt(horizontal: Vec, max_tilt: float) -> tuple[Vec, bool]:
    """Clamp the horizontal part of the unit body-z vector to ``|n_xy| ≤ sin(max_tilt)``.

    Keeps the direction (as PX4's ``ControlMath::limitTilt``); also catches ``|n_xy| ≥ 1``,
    which no attitude can produce. Returns the clamped vector and whether it was clamped.
    """
    norm = math.hypot(float(horizontal[0]), float(horizontal[1]))
    limit = math.sin(max_tilt)
    if norm <= limit:
        return horizontal, False
    return horizontal * (limit / norm), True


def attitude_from_body_z(ux: float, uy: float, yaw: float) -> tuple[float, float]:
    """ZYX roll and pitch whose body z axis has horizontal part ``(u_x, u_y)`` at ``yaw``.

    Eq. (4) with the ``1/cos φ_d`` the paper drops:
    ``φ_d = asin(u_x sinψ − u_y cosψ)``, ``θ_d = asin((u_x cosψ + u_y sinψ)/cos φ_d)``.
    Requires ``u_x² + u_y² < 1`` (see :func:`limit_tilt`).
    """
    s, c = math.sin(yaw), math.cos(yaw)
    roll = math.asin(ux * s - uy * c)
    sin_pitch = (ux * c + uy * s) / math.cos(roll)
    return roll, math.asin(max(-1.0, min(1.0, sin_pitch)))


def body_z_horizontal(roll: float, pitch: float, yaw: float) -> Vec:
    """Eq. (3): ``u_x = cφ cψ sθ + sφ sψ``, ``u_y = cφ sψ sθ − sφ cψ`` (inverse of eq. 4)."""
    cr, sr = math.cos(roll), math.sin(roll)
    sp = math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([cr * cy * sp + sr * sy, cr * sy * sp - sr * cy])


def check_observer_input(controller: str, value: str) -> None:
    """ConfigError unless ``value`` is one of :data:`OBSERVER_INPUTS`."""
    if value not in OBSERVER_INPUTS:
        raise ConfigError(
            f"{controller} observer_input must be one of {', '.join(OBSERVER_INPUTS)}, "
            f"got {value!r}"
        )


def realised_virtual_control(model: KnownModel, thrust: float, attitude: Vec) -> Vec:
    """Eq. (3) on a measured attitude: the virtual control ``u = (u_x, u_y, U)`` that
    normalised ``thrust`` along the body z axis of ``attitude`` (quaternion FRD → NED)
    realises — the horizontal body-z components and the vertical thrust in N."""
    body_z = rotation_from_quat(attitude)[:, 2]
    return np.array([body_z[0], body_z[1], thrust * model.max_thrust * body_z[2]])


def observer_input(
    kind: str,
    model: KnownModel,
    setpoint: AttitudeThrustSetpoint,
    applied: Vec,
    attitude: Vec,
) -> Vec:
    """``b u`` of eq. (6) to feed a velocity-loop observer this tick (see
    :data:`OBSERVER_INPUTS`), with the model's ``b``: ``u`` is the commanded virtual control
    ``applied`` (from :func:`setpoint_from_virtual_control`) or the one realised along the
    measured ``attitude``. Either way ``f̂`` absorbs the model's own errors (``b`` takes
    ``T/m = g``); only the attitude loop's lag is left out of it in the realised reading."""
    u = (
        realised_virtual_control(model, setpoint.thrust, attitude)
        if kind == "realised"
        else applied
    )
    result: Vec = model.input_gain * u
    return result


def setpoint_from_virtual_control(
    u: Vec, yaw: float, model: KnownModel, limits: OutputLimits
) -> tuple[AttitudeThrustSetpoint, Vec]:
    """Map the velocity-loop inputs ``u = (u_x, u_y, U)`` of eq. (3, 6) to a PX4 setpoint.

    ``(u_x, u_y)`` is tilt-limited and turned into roll and pitch at the commanded yaw
    (eq. 4); ``U`` (N, vertical) becomes total thrust ``U / (cos φ cos θ)`` with the known
    model, normalised by ``T_max`` (DESIGN 3.2.6) and clamped. Returns the setpoint and
    the inputs actually applied, which is what the observers must be fed.
    """
    horizontal, tilt_limited = limit_tilt(u[:2], limits.max_tilt)
    ux, uy = float(horizontal[0]), float(horizontal[1])
    roll, pitch = attitude_from_body_z(ux, uy, yaw)
    cos_tilt = math.cos(roll) * math.cos(pitch)
    thrust = float(u[2]) / cos_tilt / model.max_thrust
    clamped = min(max(thrust, limits.thrust_min), limits.thrust_max)
    setpoint = AttitudeThrustSetpoint(
        roll=roll,
        pitch=pitch,
        yaw=yaw,
        thrust=clamped,
        tilt_limited=tilt_limited,
        thrust_limited=clamped != thrust,
    )
    applied = np.array([ux, uy, clamped * model.max_thrust * cos_tilt])
    return setpoint, applied
