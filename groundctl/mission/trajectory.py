"""Trajectory segments → one continuous reference (position, velocity, acceleration, yaw).

Each segment starts where the previous one ended, so the reference never jumps:
point-to-point moves (takeoff, go-to, line, land) follow a minimum-jerk (quintic)
profile, whose peak speed is 1.875 × the mean; periodic paths (circle, figure-8, helix)
spin their phase up over ``ramp`` seconds so velocity starts from zero.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from groundctl.control.types import Reference, Vec

MIN_JERK_PEAK = 1.875
"""Peak speed of a quintic rest-to-rest move over its mean speed."""
MIN_JERK_ACCEL = 10.0 / math.sqrt(3.0)
"""Peak acceleration of a quintic rest-to-rest move over distance / duration²."""
MOVE_ACCEL = 2.0
"""m/s²: the most a move at a given speed may ask; a short move (a few millimetres from
where the vehicle stands to a trajectory's first point) at that speed would ask for
hundreds, and takes longer instead."""


def min_jerk(s: float) -> tuple[float, float, float]:
    """Quintic rest-to-rest profile on ``s ∈ [0, 1]``: value, first and second derivative."""
    s = min(max(s, 0.0), 1.0)
    return (
        10 * s**3 - 15 * s**4 + 6 * s**5,
        30 * s**2 - 60 * s**3 + 30 * s**4,
        60 * s - 180 * s**2 + 120 * s**3,
    )


@dataclass(frozen=True)
class Move:
    """Rest-to-rest from ``start`` to ``end`` (NED) in ``duration`` s."""

    start: Vec
    end: Vec
    duration: float
    yaw: float = 0.0

    def at(self, t: float) -> Reference:
        if self.duration <= 0:
            return Reference(self.end.copy(), yaw=self.yaw)
        s, ds, dds = min_jerk(t / self.duration)
        delta = self.end - self.start
        return Reference(
            self.start + s * delta,
            delta * ds / self.duration,
            delta * dds / self.duration**2,
            self.yaw,
        )

    @classmethod
    def at_speed(cls, start: Vec, end: Vec, speed: float, yaw: float = 0.0) -> Move:
        """A move whose peak speed is ``speed`` m/s and peak acceleration at most
        :data:`MOVE_ACCEL`; none (no time) for less than a micrometre."""
        distance = float(np.linalg.norm(end - start))
        if distance <= 1e-6:
            return cls(start, end, 0.0, yaw)
        duration = max(MIN_JERK_PEAK * distance / speed,
                       math.sqrt(MIN_JERK_ACCEL * distance / MOVE_ACCEL))  # fmt: skip
        return cls(start, end, duration, yaw)


@dataclass(frozen=True)
class Hold:
    point: Vec
    duration: float
    yaw: float = 0.0

    def at(self, t: float) -> Reference:
        return Reference(self.point.copy(), yaw=self.yaw)


@dataclass(frozen=True)
class Periodic:
    """A closed horizontal path (plus an optional climb) through the start point.

    ``shape``: ``circle`` (radius ``size``) or ``figure8`` (lemniscate of Gerono,
    half-width ``size``), ``rate`` rad/s of phase between a linear spin-up and
    spin-down of ``ramp`` s each, ``laps`` times around, climbing at ``climb`` m/s
    (NED: negative is up).
    """

    shape: str
    start: Vec
    size: float
    rate: float
    laps: float
    ramp: float = 1.0
    climb: float = 0.0
    yaw: float = 0.0

    @property
    def duration(self) -> float:
        # the phase spins up over the first ``ramp`` s and down over the last
        return 2 * math.pi * self.laps / self.rate + self.ramp

    def _phase(self, t: float) -> tuple[float, float, float]:
        rate, ramp, end = self.rate, self.ramp, self.duration
        if ramp > 0 and t < ramp:
            return rate * t * t / (2 * ramp), rate * t / ramp, rate / ramp
        if ramp > 0 and t > end - ramp:
            left = end - t
            total = rate * (end - ramp)
            return total - rate * left * left / (2 * ramp), rate * left / ramp, -rate / ramp
        return rate * (t - ramp / 2), rate, 0.0

    def at(self, t: float) -> Reference:
        t = min(max(t, 0.0), self.duration)
        phi, dphi, ddphi = self._phase(t)
        r, cos, sin = self.size, math.cos(phi), math.sin(phi)
        # plain floats, three arrays at the end: this runs on every tick
        if self.shape == "circle":  # centred so that phase 0 is the start point
            x, y = r * (cos - 1), r * sin
            dx, dy = -r * sin, r * cos
            ddx, ddy = -r * cos, -r * sin
        else:  # Gerono: x = A sin φ, y = (A/2) sin 2φ
            sin2, cos2 = math.sin(2 * phi), math.cos(2 * phi)
            x, y = r * sin, r / 2 * sin2
            dx, dy = r * cos, r * cos2
            ddx, ddy = -r * sin, -2 * r * sin2
        north, east, down = self.start.tolist()
        return Reference(
            np.array([north + x, east + y, down + self.climb * t]),
            np.array([dx * dphi, dy * dphi, self.climb]),
            np.array([ddx * dphi**2 + dx * ddphi, ddy * dphi**2 + dy * ddphi, 0.0]),
            self.yaw,
        )

    def peak_acceleration(self) -> float:
        """Horizontal acceleration at full rate (m/s²), for feasibility checks."""
        peak = 1.0 if self.shape == "circle" else math.sqrt(5.0)
        return self.size * self.rate**2 * peak


class Segment(Protocol):
    """A piece of the reference: a move, a hold, a periodic path, a file's trajectory or
    segments back to back."""

    @property
    def duration(self) -> float: ...

    def at(self, t: float) -> Reference: ...


class Trajectory:
    """Segments back to back; ``at(t)`` past the end holds the final point."""

    def __init__(self, segments: Sequence[Segment]) -> None:
        if not segments:
            raise ValueError("a trajectory needs at least one segment")
        self.segments = segments
        self.starts: list[float] = np.cumsum([0.0] + [s.duration for s in segments[:-1]]).tolist()
        self.duration = self.starts[-1] + float(segments[-1].duration)

    def at(self, t: float) -> Reference:
        index = self.segment_at(t)
        segment = self.segments[index]
        return segment.at(min(t - self.starts[index], segment.duration))

    def segment_at(self, t: float) -> int:
        return min(max(bisect.bisect_right(self.starts, t) - 1, 0), len(self.segments) - 1)
