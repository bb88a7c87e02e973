"""One interface for every mocap backend: timestamped NED poses of a named rigid body,
live statistics, and velocity from the pose stream (DESIGN 6).

A backend calls :meth:`PoseTracker.add` for each frame it decodes (already in NED/FRD)
and :meth:`PoseTracker.malformed` for each datagram it could not use. Dropouts hold the
last good sample; its age tells the guard how stale it is.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from groundctl.control.filters import VelocityFilter
from groundctl.control.types import Vec
from labspec.ranges import obeys


@dataclass(frozen=True)
class PoseSample:
    """A rigid body's pose in NED/FRD as received."""

    body: str
    position: Vec
    attitude: Vec
    """Quaternion ``[w, x, y, z]``, FRD → NED."""
    velocity: Vec
    """NED m/s from the pose stream (see :class:`VelocityFilter` for its delay)."""
    valid: bool
    """Tracked in this frame; False samples are never the "last good" one."""
    received: float
    """Monotonic s when the frame arrived."""
    source_time: float | None = None
    """The server's own timestamp (s), when the protocol carries one."""
    latency: float | None = None
    """Server-side latency (exposure → transmit, s), when the protocol carries it."""
    frame: int | None = None


@dataclass(frozen=True)
class MocapStats:
    received: int
    """Frames that carried the body (tracked or not)."""
    rate_hz: float
    """Over the last second of arrivals."""
    age: float
    """s since the newest good sample (inf before the first)."""
    jitter: float
    """s, standard deviation of the inter-arrival time over the last second."""
    dropouts: int
    """Frames missing from the server's frame numbering."""
    lost: int
    """Frames in which the body was not tracked (occlusion)."""
    malformed: int
    """Datagrams that could not be decoded."""
    refused: int = 0
    """Tracked poses refused by :mod:`labspec.ranges` (a position no lab has, a
    non-finite value): not used, not counted as occlusions."""


class PoseTracker:
    """Thread-safe newest sample and statistics for one rigid body."""

    def __init__(self, body: str, velocity_cutoff_hz: float = 20.0) -> None:
        self.body = body
        self.velocity = VelocityFilter(velocity_cutoff_hz)
        self.lock = threading.Lock()
        self.latest_good: PoseSample | None = None
        self.newest: PoseSample | None = None
        self.arrivals: deque[float] = deque(maxlen=4000)
        self.received = 0
        self.dropouts = 0
        self.lost = 0
        self.malformed_count = 0
        self.refused = 0
        self.last_frame: int | None = None
        self.listeners: list[Callable[[PoseSample], None]] = []

    def malformed(self) -> None:
        with self.lock:
            self.malformed_count += 1

    def add(
        self,
        position: Vec,
        attitude: Vec,
        valid: bool,
        received: float | None = None,
        source_time: float | None = None,
        latency: float | None = None,
        frame: int | None = None,
    ) -> PoseSample:
        now = time.monotonic() if received is None else received
        refused = False
        if valid and not (
            obeys("position", position) and obeys("quaternion norm", math.hypot(*attitude))
        ):
            refused, valid = True, False
        with self.lock:
            if frame is not None and self.last_frame is not None and frame > self.last_frame + 1:
                self.dropouts += frame - self.last_frame - 1
            if frame is not None:
                self.last_frame = frame
            self.received += 1
            self.arrivals.append(now)
            if valid:  # difference on the source's clock when it has one: arrival times
                # bunch up after a network or scheduling stall, exposure times do not
                clock = now if source_time is None else source_time
                velocity = self.velocity.update(clock, position)
            else:
                if refused:
                    self.refused += 1
                else:
                    self.lost += 1
                velocity = self.velocity.velocity
            sample = PoseSample(
                self.body, position, attitude, velocity, valid, now, source_time, latency, frame
            )
            self.newest = sample
            if valid:
                self.latest_good = sample
            listeners = list(self.listeners)
        for listener in listeners:
            listener(sample)
        return sample

    def subscribe(self, listener: Callable[[PoseSample], None]) -> Callable[[], None]:
        """Call ``listener`` with every sample as it is added (on the decoding thread);
        returns what unsubscribes it."""
        with self.lock:
            self.listeners.append(listener)

        def unsubscribe() -> None:
            with self.lock:
                if listener in self.listeners:
                    self.listeners.remove(listener)

        return unsubscribe

    def stats(self, now: float | None = None) -> MocapStats:
        now = time.monotonic() if now is None else now
        with self.lock:
            recent = []  # newest first, stopping at a second old: this runs every tick
            for t in reversed(self.arrivals):
                if now - t > 1.0:
                    break
                recent.append(t)
            recent.reverse()
            gaps = np.diff(recent) if len(recent) > 2 else np.zeros(0)
            age = math.inf if self.latest_good is None else now - self.latest_good.received
            return MocapStats(
                received=self.received,
                rate_hz=float(len(recent) - 1) / (recent[-1] - recent[0])
                if len(recent) > 2
                else 0.0,
                age=age,
                jitter=float(np.std(gaps)) if len(gaps) else 0.0,
                dropouts=self.dropouts,
                lost=self.lost,
                malformed=self.malformed_count,
                refused=self.refused,
            )


class MocapSource(Protocol):
    """What the runtime uses: start, the newest good sample, statistics, stop."""

    body: str

    async def start(self, timeout: float = 5.0) -> None: ...

    def latest(self) -> PoseSample | None: ...

    def stats(self) -> MocapStats: ...

    def on_pose(self, listener: Callable[[PoseSample], None]) -> Callable[[], None]:
        """Call ``listener`` with every new sample the moment it is decoded (the control
        loop's tick on mocap); returns what unsubscribes it."""
        ...

    async def stop(self) -> None: ...
