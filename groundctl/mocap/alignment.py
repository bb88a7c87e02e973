"""How a lab's mocap lines up with the vehicle (``groundctl lab-check``), from the mocap's
poses and the vehicle's own attitude and magnetometer: pure, every input given.

- **Heading.** The magnetometer, levelled with PX4's roll and pitch, gives the body's
  heading from magnetic north; with the declination, from true north. The mocap's yaw
  minus that is how far the mocap world is turned (``--mocap-yaw``). Indoors steel bends
  the field by tens of degrees: a hint, with the tolerance said.
- **Delay.** The tilt (the angle of the body's z axis from down: the same whatever the
  rigid body's or the world's yaw) as the mocap saw it, on its arrival times, against PX4's
  own estimate on PX4's clock mapped onto ours: the lag that best lines them up is the
  time from the motion to the mocap's arrival.
- **Body alignment.** Over the motion, each rotation between two instants as the
  vehicle's body felt it is the same rotation as the rigid body's, seen through the
  alignment ``A`` (``r_vehicle = A r_mocap`` for their rotation vectors): ``A`` by Kabsch's
  method over many pairs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundctl.control.rotations import euler_from_quat, quat_from_rotation, rotation_from_quat
from groundctl.control.types import Vec

RESAMPLE = 0.001
"""s between the points the tilt is resampled on."""
MIN_TILT_SWING = 3.0
"""deg of tilt motion needed before a delay is measured (a hand's turn gives 20, a hover
under groundctl identify's excitation 4–6)."""
PAIR_MIN_ANGLE = 5.0
"""deg a rotation between two instants must reach to count for the body alignment."""


def _wrap_deg(angle: float) -> float:
    return (angle + 180.0) % 360.0 - 180.0


def tilt_deg(q: Vec) -> float:
    """The angle of the body's z axis from down, deg."""
    w, x, y, z = (float(v) for v in q)
    cos_tilt = (1.0 - 2.0 * (x * x + y * y)) / (w * w + x * x + y * y + z * z)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))


def magnetic_heading(attitude: Vec, field_frd: Vec) -> float:
    """The body's heading from magnetic north (deg, east positive), from the field in
    body axes levelled with ``attitude``'s roll and pitch."""
    roll, pitch, _ = euler_from_quat(attitude)
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    bx, by, bz = (float(v) for v in field_frd)
    forward = bx * cp + by * sr * sp + bz * cr * sp
    right = by * cr - bz * sr
    return math.degrees(math.atan2(-right, forward))


@dataclass(frozen=True)
class Heading:
    world_yaw_deg: float
    """How far the mocap world is turned from true north (``--mocap-yaw``)."""
    spread_deg: float
    """The largest departure of one sample from it."""
    samples: int


def world_heading(
    mocap_yaws_deg: Sequence[float], magnetic_deg: Sequence[float], declination_deg: float
) -> Heading:
    """The mocap world's yaw from north: the vehicle's true heading (magnetic plus the
    declination) minus its mocap yaw, averaged on the circle."""
    offsets = np.radians(
        [
            _wrap_deg(m + declination_deg - y)
            for y, m in zip(mocap_yaws_deg, magnetic_deg, strict=True)
        ]
    )
    mean = math.degrees(
        math.atan2(float(np.mean(np.sin(offsets))), float(np.mean(np.cos(offsets))))
    )
    spread = max((abs(_wrap_deg(math.degrees(o) - mean)) for o in offsets), default=math.nan)
    return Heading(mean, spread, len(offsets))


@dataclass(frozen=True)
class Delay:
    seconds: float
    """How much later the mocap shows a motion than the vehicle's own estimate."""
    correlation: float
    """Of the two tilt histories lined up (1: the same shape)."""
    swing_deg: float
    """The tilt's range over the record: too small and no delay can be told."""


def delay(
    mocap_times: Vec,
    mocap_tilts: Vec,
    vehicle_times: Vec,
    vehicle_tilts: Vec,
    most: float = 0.3,
    min_swing: float = MIN_TILT_SWING,
) -> Delay | None:
    """The lag of the mocap's tilt (deg, on its arrival times) behind the vehicle's (on
    its own clock, mapped onto ours), within ``most`` s; None without ``min_swing`` deg of
    motion."""
    start = max(mocap_times[0], vehicle_times[0]) + most
    end = min(mocap_times[-1], vehicle_times[-1]) - most
    if end - start < 2.0:
        return None
    grid = np.arange(start, end, RESAMPLE)
    seen = np.interp(grid, mocap_times, mocap_tilts)
    swing = float(seen.max() - seen.min())
    if swing < min_swing:
        return None
    seen = seen - seen.mean()
    steps = round(most / RESAMPLE)
    lags = np.arange(-steps, steps + 1)
    scores = np.empty(len(lags))
    for k, lag in enumerate(lags):
        felt = np.interp(grid - lag * RESAMPLE, vehicle_times, vehicle_tilts)
        felt = felt - felt.mean()
        scores[k] = float(seen @ felt) / (float(np.linalg.norm(seen) * np.linalg.norm(felt)) or 1.0)
    best = int(np.argmax(scores))
    shift = 0.0
    if 0 < best < len(lags) - 1:  # the peak between the grid's points
        a, b, c = scores[best - 1], scores[best], scores[best + 1]
        shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c != 0 else 0.0
    return Delay(float((lags[best] + shift) * RESAMPLE), float(scores[best]), swing)


def _rotation_vector(r: Vec) -> Vec:
    q = quat_from_rotation(r)
    w = max(-1.0, min(1.0, float(q[0])))
    angle = 2.0 * math.acos(abs(w))
    axis = q[1:] * (1.0 if w >= 0 else -1.0)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-12:
        return np.zeros(3)
    result: Vec = axis / norm * angle
    return result


@dataclass(frozen=True)
class BodyAlignment:
    rotation: Vec
    """``A``: FRD ← the rigid body's axes as read (3×3)."""
    residual_deg: float
    """The rms angle between each pair's rotation axes after ``A``."""
    pairs: int

    @property
    def euler_deg(self) -> tuple[float, float, float]:
        return tuple(math.degrees(a) for a in euler_from_quat(quat_from_rotation(self.rotation)))  # type: ignore[return-value]


def body_alignment(
    mocap: Sequence[Vec], vehicle: Sequence[Vec], step: int = 60
) -> BodyAlignment | None:
    """``A`` from attitudes sampled at the same instants (mocap as read, vehicle's own):
    pairs ``step`` samples apart (0.5 s at 120 Hz) whose rotation reaches
    :data:`PAIR_MIN_ANGLE`; None without three such pairs, or when they all turn about
    one axis (any turn about it would fit: the vehicle was not tilted)."""
    rm = [rotation_from_quat(q) for q in mocap]
    rv = [rotation_from_quat(q) for q in vehicle]
    from_mocap, from_vehicle = [], []
    for i in range(0, len(rm) - step, max(1, step // 2)):
        a = _rotation_vector(rm[i].T @ rm[i + step])
        b = _rotation_vector(rv[i].T @ rv[i + step])
        if math.degrees(float(np.linalg.norm(a))) >= PAIR_MIN_ANGLE:
            from_mocap.append(a)
            from_vehicle.append(b)
    if len(from_mocap) < 3:
        return None
    m, v = np.asarray(from_mocap), np.asarray(from_vehicle)
    h = m.T @ v
    u, spread, vt = np.linalg.svd(h)
    if spread[1] < 0.05 * spread[0]:
        return None
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation: Vec = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    mapped = m @ rotation.T
    cosines = np.sum(mapped * v, axis=1) / (
        np.linalg.norm(mapped, axis=1) * np.linalg.norm(v, axis=1)
    )
    residual = math.degrees(float(np.sqrt(np.mean(np.arccos(np.clip(cosines, -1.0, 1.0)) ** 2))))
    return BodyAlignment(rotation, residual, len(m))
