"""Forward mocap to the vehicle as PX4's EKF2 wants it (DESIGN 6, px4_sim.md §2):
VISION_POSITION_ESTIMATE through MAVSDK's mocap plugin, at a set mean rate (≥ 30 Hz) with
a pose covariance, ``reset_counter`` bumped after each tracking loss so EKF2 resets
instead of fusing a jump. (MOCAP-typed ODOMETRY would land in PX4's mocap topic, which
EKF2 does not fuse; MAVSDK's ``set_odometry`` defaults to that type.)
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

from groundctl.control.rotations import euler_from_quat
from groundctl.link.forward_schedule import ForwardSchedule
from groundctl.mocap.source import MocapSource


@dataclass
class ForwardStats:
    sent: int = 0
    failed: int = 0
    """Sends MAVSDK refused (e.g. NO_SYSTEM while the link is down): counted, retried."""
    skipped_stale: int = 0
    resets: int = 0
    latency: deque[float] | None = None
    """s from a sample's arrival to its message leaving through MAVSDK (recent ones)."""

    def percentile(self, q: float) -> float:
        values = sorted(self.latency or ())
        if not values:
            return math.nan
        return values[min(len(values) - 1, int(q / 100 * len(values)))]


class VisionForwarder:
    """Sends the newest good pose at ``rate_hz``; nothing when it is stale."""

    def __init__(
        self,
        system: Any,
        source: MocapSource,
        rate_hz: float = 50.0,
        stale_after: float = 0.2,
        position_sigma: float = 0.005,
        angle_sigma: float = 0.01,
    ) -> None:
        from mavsdk.plugins.mocap import Mocap

        if not rate_hz >= 30.0:
            raise ValueError(f"PX4 needs external vision at >= 30 Hz, got {rate_hz!r}")
        # MAVSDK's send is a non-blocking call into its C core; the asyncio wrapper's
        # thread-pool hop added tens of ms, so call it directly.
        self.mocap = Mocap(system._system)
        self.source = source
        self.rate_hz = rate_hz
        self.stale_after = stale_after
        self.position_var = position_sigma**2
        self.angle_var = angle_sigma**2
        self.reset_counter = 0
        self.was_stale = False
        self.stats = ForwardStats(latency=deque(maxlen=5000))
        self.task: asyncio.Task[None] | None = None

    def _covariance(self) -> list[float]:
        """Upper triangle of the 6 × 6 pose covariance (x, y, z, roll, pitch, yaw)."""
        cov = [0.0] * 21
        index = 0
        for row in range(6):
            for col in range(row, 6):
                if row == col:
                    cov[index] = self.position_var if row < 3 else self.angle_var
                index += 1
        return cov

    async def send_once(self) -> bool:
        from mavsdk.asyncio.plugins.mocap import (
            AngleBody,
            Covariance,
            PositionBody,
            VisionPositionEstimate,
        )

        sample = self.source.latest()
        now = time.monotonic()
        if sample is None or now - sample.received > self.stale_after:
            self.stats.skipped_stale += 1
            self.was_stale = True
            return False
        if self.was_stale:
            self.reset_counter = (self.reset_counter + 1) % 256
            self.stats.resets += 1
            self.was_stale = False
        roll, pitch, yaw = euler_from_quat(sample.attitude)
        x, y, z = (float(v) for v in sample.position)
        estimate = VisionPositionEstimate(
            0,  # "now": MAVSDK stamps it
            PositionBody(x, y, z),
            AngleBody(roll, pitch, yaw),
            Covariance(self._covariance()),
            self.reset_counter,
        )
        from mavsdk.plugins.mocap import MocapError

        try:
            self.mocap.set_vision_position_estimate(estimate)
        except MocapError:  # the link is down: the next sample tries again
            self.stats.failed += 1
            return False
        assert self.stats.latency is not None
        self.stats.latency.append(time.monotonic() - sample.received)
        self.stats.sent += 1
        return True

    async def run(self) -> None:
        """Forward each new sample as it arrives, ``rate_hz`` times a second on average
        (``ForwardSchedule``): the message leaves within a millisecond of the pose, not
        on a clock of its own."""
        schedule = ForwardSchedule(self.rate_hz)
        while True:
            sample = self.source.latest()
            if sample is not None and schedule.take(sample.received):
                await self.send_once()
            elif (
                sample is None or time.monotonic() - sample.received > self.stale_after
            ) and not self.was_stale:
                await self.send_once()  # records the staleness, sends nothing
            await asyncio.sleep(0.001)

    def start(self) -> None:
        self.task = asyncio.create_task(self.run())

    async def stop(self) -> None:
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self.task
