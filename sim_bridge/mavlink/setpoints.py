"""Offboard setpoints as PX4's ``mavlink_receiver`` reads them (DESIGN 5.4).

SET_ATTITUDE_TARGET ``type_mask``: bits 0–2 ignore roll/pitch/yaw rate, bit 5 uses
``thrust_body``, bit 6 ignores the throttle, bit 7 ignores the attitude; ``q`` is body
FRD → NED, w first; thrust is normalised, ``thrust_body[2] = −thrust`` for a
multicopter. A message that carries no thrust is no proof of life (PX4 PR #27627).
SET_POSITION_TARGET_LOCAL_NED ``type_mask``: bits 0–2 position, 3–5 velocity, 6–8
acceleration, 10 yaw, 11 yaw rate ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from groundctl.control.types import Vec
from labspec.ranges import check, unit_quaternion

ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE = 1, 2, 4
THRUST_BODY_SET, THROTTLE_IGNORE, ATTITUDE_IGNORE = 32, 64, 128
POS_IGNORE, VEL_IGNORE, ACC_IGNORE = 0b111, 0b111 << 3, 0b111 << 6
YAW_IGNORE, YAW_RATE_IGNORE_POS = 1 << 10, 1 << 11
FRAME_LOCAL_NED, FRAME_BODY_NED = 1, 8


class SetpointError(ValueError):
    """A setpoint that must not be flown; the text goes out as STATUSTEXT."""


@dataclass(frozen=True)
class AttitudeTarget:
    attitude: Vec | None
    """Unit quaternion, or None when the attitude is ignored (rates only)."""
    body_rates: Vec
    """rad/s; ignored components are 0."""
    thrust: float | None
    """Normalised [0, 1]; None when the message carried none."""
    kind: Literal["attitude"] = field(default="attitude", init=False, repr=False)

    @property
    def proof_of_life(self) -> bool:
        return self.thrust is not None


@dataclass(frozen=True)
class PositionTarget:
    position: Vec | None
    velocity: Vec | None
    acceleration: Vec | None
    yaw: float | None
    yaw_rate: float | None
    kind: Literal["position"] = field(default="position", init=False, repr=False)

    proof_of_life = True


def attitude_target(
    type_mask: int, q: list[float], rates: list[float], thrust: float, thrust_body: list[float]
) -> AttitudeTarget:
    """Decode SET_ATTITUDE_TARGET, or raise :class:`SetpointError`."""
    what = "SET_ATTITUDE_TARGET"
    attitude = None if type_mask & ATTITUDE_IGNORE else unit_quaternion(q, what)
    body_rates = np.zeros(3)
    for i, bit in enumerate((ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE)):
        if not type_mask & bit:
            body_rates[i] = rates[i]
    check("body rate", body_rates, what)
    value: float | None = None
    if type_mask & THRUST_BODY_SET:
        value = -float(thrust_body[2])
    elif not type_mask & THROTTLE_IGNORE:
        value = float(thrust)
    if value is not None:
        if -1e-6 <= value <= 1.0 + 1e-6:  # float32 rounding of 0 and 1
            value = min(max(value, 0.0), 1.0)
        value = float(check("thrust", value, what)[0])
    if attitude is None and type_mask & 0b111 == 0b111:
        raise SetpointError("Offboard: attitude target with nothing set, ignored")
    return AttitudeTarget(attitude, body_rates, value)


def position_target(
    type_mask: int, frame: int, values: list[float], yaw: float, yaw_rate: float, yaw_now: float
) -> PositionTarget:
    """Decode SET_POSITION_TARGET_LOCAL_NED (``values`` = x, y, z, vx, vy, vz, ax, ay, az),
    or raise :class:`SetpointError`. ``yaw_now`` rotates body-frame velocities."""
    if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
        raise SetpointError(f"Offboard: frame {frame} unsupported, ignored")
    v = np.array(values, dtype=np.float64)

    def part(mask: int, offset: int, name: str) -> Vec | None:
        if type_mask & mask == mask:
            return None
        if type_mask & mask:
            raise SetpointError(f"Offboard: partial {name} not supported, ignored")
        return check(name, v[offset : offset + 3], "SET_POSITION_TARGET_LOCAL_NED").copy()

    position = part(POS_IGNORE, 0, "position")
    velocity = part(VEL_IGNORE, 3, "velocity")
    acceleration = part(ACC_IGNORE, 6, "acceleration")
    if frame == FRAME_BODY_NED:
        if position is not None:
            raise SetpointError("Offboard: body-frame position unsupported, ignored")
        c, s = math.cos(yaw_now), math.sin(yaw_now)
        rotate = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        velocity = None if velocity is None else rotate @ velocity
        acceleration = None if acceleration is None else rotate @ acceleration
    if position is None and velocity is None and acceleration is None:
        raise SetpointError("Offboard: position target with nothing set, ignored")
    yaw_value = None if type_mask & YAW_IGNORE else float(yaw)
    rate_value = None if type_mask & YAW_RATE_IGNORE_POS else float(yaw_rate)
    for quantity, x in (("angle", yaw_value), ("body rate", rate_value)):
        if x is not None:
            check(quantity, x, "SET_POSITION_TARGET_LOCAL_NED yaw")
    return PositionTarget(position, velocity, acceleration, yaw_value, rate_value)
