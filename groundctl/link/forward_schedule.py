"""When to forward a mocap pose to the vehicle: each new sample on arrival, at a set
mean rate (DESIGN 6: external vision at ≥ 30 Hz). Pure, so it is tested on exact times."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

EARLY = 0.25
"""How early, in periods, a sample may fill its slot (mocap jitter around the rate)."""


@dataclass
class ForwardSchedule:
    """Slots fall due every ``1 / rate_hz`` s; the first new sample that arrives no more
    than ``EARLY`` of a period before a slot fills it, and the next slot is one period
    after that slot, not after the send. So 120 Hz frames go out at 50 Hz on average
    (gaps of 16.7 and 25 ms), each within the poll of its arrival. A mocap slower than
    the rate is forwarded frame by frame; after a gap longer than a period the slots
    restart from the sample, so a stall is not made up with a burst."""

    rate_hz: float
    next_due: float = field(default=-math.inf, init=False)
    last_received: float = field(default=-math.inf, init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz must be a positive number, got {self.rate_hz!r}")

    def take(self, received: float) -> bool:
        """True if the sample that arrived at ``received`` (s) is to be sent now."""
        period = 1.0 / self.rate_hz
        if received <= self.last_received or received < self.next_due - EARLY * period:
            return False
        self.last_received = received
        if received >= self.next_due + period:
            self.next_due = received + period
        else:
            self.next_due += period
        return True
