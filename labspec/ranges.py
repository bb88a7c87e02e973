"""One rule per quantity for every value that arrives from outside — mocap frames,
MAVLink messages, telemetry — checked where it enters, on the ground side and on the
vehicle side alike: finite, and within what a motion-capture lab can produce. A value
outside is refused whole, with a reason naming the quantity, its value and its range.

The bounds are generous (a flight controller must not refuse a legal flight) but
finite, so nothing downstream — a fused estimate, an int32 wire field, a log — can
overflow: a 10 km local frame is in range of GLOBAL_POSITION_INT's 1e-7° fields and of
LOCAL_POSITION_NED's float32s at millimetre resolution.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from groundctl.control.types import Vec


@dataclass(frozen=True)
class Range:
    low: float
    high: float
    unit: str


RANGES: dict[str, Range] = {
    "position": Range(-1.0e4, 1.0e4, "m"),
    "velocity": Range(-100.0, 100.0, "m/s"),
    "acceleration": Range(-200.0, 200.0, "m/s²"),
    "angle": Range(-4.0 * math.pi, 4.0 * math.pi, "rad"),
    "body rate": Range(-35.0, 35.0, "rad/s"),  # 2000 °/s: a flight controller gyro's range
    "thrust": Range(0.0, 1.0, "(normalised)"),
    "quaternion norm": Range(0.5, 1.5, ""),  # its length before normalising: far from 1,
    # it is not an attitude
}
"""Quantity → its accepted closed interval."""


class OutOfRangeError(ValueError):
    """A value from outside that breaks its quantity's rule; ``reason`` is short enough
    for a STATUSTEXT and the same for every value of that kind (it counts them)."""

    def __init__(self, what: str, quantity: str, value: float) -> None:
        r = RANGES[quantity]
        shown = f"{value:.3g}" if math.isfinite(value) else str(value)
        kind = "out of range" if math.isfinite(value) else "not finite"
        self.reason = f"{what}: {quantity} {kind}"
        super().__init__(f"{what}: {quantity} {shown} outside [{r.low:g}, {r.high:g}] {r.unit}")


def _first_broken(quantity: str, values: list[float]) -> float | None:
    """The first of ``values`` that breaks ``quantity``'s rule (a NaN fails every
    comparison, an infinity the bounds), or None. Plain Python: the values are a pose or
    a setpoint, a handful of numbers, and this runs on every frame's way to the loop."""
    r = RANGES[quantity]
    low, high = r.low, r.high
    for value in values:
        if not low <= value <= high:
            return value
    return None


def check(quantity: str, values: Iterable[float] | float, what: str) -> Vec:
    """``values`` as a float array if every one obeys ``quantity``'s rule, else
    :class:`OutOfRangeError` for the first that does not."""
    array = np.atleast_1d(np.asarray(values, dtype=np.float64))
    broken = _first_broken(quantity, array.ravel().tolist())
    if broken is not None:
        raise OutOfRangeError(what, quantity, broken)
    return array


def unit_quaternion(q: Iterable[float], what: str) -> Vec:
    """``q`` normalised, if it is finite and its norm obeys the rule."""
    quat = np.asarray(q if isinstance(q, np.ndarray) else list(q), dtype=np.float64)
    values = quat.ravel().tolist()
    norm = math.hypot(*values)
    if not math.isfinite(norm):  # a NaN or an infinity among them
        raise OutOfRangeError(what, "quaternion norm", math.nan)
    if _first_broken("quaternion norm", [norm]) is not None:
        raise OutOfRangeError(what, "quaternion norm", norm)
    result: Vec = quat / norm
    return result


def obeys(quantity: str, values: Iterable[float] | float) -> bool:
    """Whether every one of ``values`` obeys ``quantity``'s rule."""
    if isinstance(values, float):  # the fast ways first: every frame's way to the loop
        listed = [values]
    elif isinstance(values, np.ndarray):
        listed = values.ravel().tolist()
    else:
        listed = np.asarray(values, dtype=np.float64).ravel().tolist()
    return _first_broken(quantity, listed) is None
