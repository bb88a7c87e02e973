"""Forward mocap to the vehicle as PX4's EKF2 wants it (DESIGN 6, px4_sim.md §2):
VISION_POSITION_ESTIMATE through MAVSDK's mocap plugin, at a set mean rate (≥ 30 Hz) with
a pose covariance, ``reset_counter`` bumped after each tracking loss so EKF2 resets
instead of fusing a jump. A lost link does not end it: while the vehicle is silent (no
telemetry for ``LINK_WINDOW``) or MAVSDK refuses the send, it counts what it could not
deliver, keeps trying, and says when it lost the link and when it resumed. (MOCAP-typed
ODOMETRY would land in PX4's mocap topic, which EKF2 does not fuse; MAVSDK's
``set_odometry`` defaults to that type.)
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable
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


LINK_WINDOW = 1.0
"""s without telemetry after which the forwarder calls the link down (the guard's
default link timeout)."""


class VisionForwarder:
    """Sends the newest good pose at ``rate_hz``; nothing when it is stale.
    ``link_age`` (s since the vehicle was last heard) and ``say`` (an event for the log)
    come from the vehicle link."""

    def __init__(
        self,
        system: Any,
        source: MocapSource,
        rate_hz: float = 50.0,
        stale_after: float = 0.2,
        position_sigma: float = 0.005,
        angle_sigma: float = 0.01,
        link_age: Callable[[], float] = lambda: 0.0,
        say: Callable[[str], None] = lambda text: None,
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
        self.link_age = link_age
        self.say = say
        self.down_since: float | None = None
        self.down_failed = 0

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

        silent = self.link_age() > LINK_WINDOW
        try:
            self.mocap.set_vision_position_estimate(estimate)
        except MocapError as err:  # e.g. NO_SYSTEM: the next sample tries again
            self._link_down(now, f"MAVSDK refused it ({getattr(err, '_result', err)})")
            return False
        if silent:  # handed to MAVSDK, but nobody is known to hear it
            self._link_down(now, f"the vehicle is silent for over {LINK_WINDOW:g} s")
            return False
        if self.down_since is not None:
            self.say(f"vision forwarding resumed after {now - self.down_since:.1f} s "
                     f"({self.down_failed} poses not delivered)")  # fmt: skip
            self.down_since = None
        assert self.stats.latency is not None
        self.stats.latency.append(time.monotonic() - sample.received)
        self.stats.sent += 1
        return True

    def _link_down(self, now: float, why: str) -> None:
        self.stats.failed += 1
        if self.down_since is None:
            self.down_since, self.down_failed = now, 0
            self.say(f"vision forwarding: link lost ({why}); retrying")
        self.down_failed += 1

    async def run(self) -> None:
        """Forward each new sample as it arrives, ``rate_hz`` times a second on average
        (``ForwardSchedule``): the message leaves within a millisecond of the pose, not
        on a clock of its own."""
        schedule = ForwardSchedule(self.rate_hz)
        while True:
            try:
                sample = self.source.latest()
                if sample is not None and schedule.take(sample.received):
                    await self.send_once()
                elif (
                    sample is None or time.monotonic() - sample.received > self.stale_after
                ) and not self.was_stale:
                    await self.send_once()  # records the staleness, sends nothing
            except Exception as err:  # anything else MAVSDK raises: never end forwarding
                self._link_down(time.monotonic(), f"{type(err).__name__}: {err}")
            await asyncio.sleep(0.001)

    def start(self) -> None:
        self.task = asyncio.create_task(self.run())

    async def stop(self) -> None:
        """Stop forwarding; whatever ended the task is said, never raised: the flight it
        served is already scored."""
        if self.task is not None:
            self.task.cancel()
            try:
                await self.task
            except asyncio.CancelledError:
                pass
            except Exception as err:
                self.say(f"vision forwarding had ended: {type(err).__name__}: {err}")
