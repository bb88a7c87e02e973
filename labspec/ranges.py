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
import numpy.typing as npt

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


def _breaks(quantity: str, array: Vec) -> npt.NDArray[np.bool_]:
    """Per value: whether it breaks ``quantity``'s rule (non-finite or outside)."""
    r = RANGES[quantity]
    return ~(np.isfinite(array) & (array >= r.low) & (array <= r.high))


def check(quantity: str, values: Iterable[float] | float, what: str) -> Vec:
    """``values`` as a float array if every one obeys ``quantity``'s rule, else
    :class:`OutOfRangeError` for the first that does not."""
    array = np.atleast_1d(np.asarray(values, dtype=np.float64))
    bad = _breaks(quantity, array)
    if np.any(bad):
        raise OutOfRangeError(what, quantity, float(array[np.argmax(bad)]))
    return array


def unit_quaternion(q: Iterable[float], what: str) -> Vec:
    """``q`` normalised, if it is finite and its norm obeys the rule."""
    quat = np.asarray(list(q), dtype=np.float64)
    if not np.all(np.isfinite(quat)):
        raise OutOfRangeError(what, "quaternion norm", math.nan)
    norm = float(np.linalg.norm(quat))
    check("quaternion norm", norm, what)
    result: Vec = quat / norm
    return result


def obeys(quantity: str, values: Iterable[float] | float) -> bool:
    """Whether every one of ``values`` obeys ``quantity``'s rule."""
    return not bool(np.any(_breaks(quantity, np.asarray(values, dtype=np.float64))))
