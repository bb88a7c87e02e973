"""When the control loop runs: precisely at fixed deadlines, or the moment a new pose
arrives (with the pose's path rehearsed just before it is due).

asyncio's own timers are not precise enough for a 100 Hz loop: the event loop waits in
``epoll`` with its timeout rounded up to the millisecond, so a bare ``asyncio.sleep``
deadline loop runs 1–1.5 ms late at the median. :class:`DeadlineTimer` sleeps in a
thread (``nanosleep``) and wakes the loop through its self-pipe, which ``epoll`` answers
at once, a little ahead of the deadline. :class:`PoseWakeup` resolves a waiting tick
from the pose source's own callback, on the event loop or from the source's thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

from groundctl.mocap.source import PoseSample

REHEARSAL_LEAD = 0.0015
"""s before the next pose is due that :class:`Rehearsal` runs: asyncio's timers fire up
to a millisecond late (``epoll``'s timeout is rounded up), so it still runs before a
pose that is on time, within about a millisecond of it."""


def _resolve(future: asyncio.Future[Any], value: Any) -> None:
    if not future.done():
        future.set_result(value)


WAKE_AHEAD = 0.0006
"""s before a deadline the timer thread wakes the loop: waking a thread and then the
event loop from idle takes 0.1–0.4 ms on a virtual machine; the rest is waited out by
handing the loop round (``asyncio.sleep(0)``: datagrams are still handled), at most
this long per tick."""


class DeadlineTimer:
    """Sleep until an absolute ``time.monotonic()`` deadline: a thread sleeps to
    WAKE_AHEAD before it, the loop takes the last fraction of a millisecond in turns.
    One waiter at a time: the control loop."""

    def __init__(self) -> None:
        self._changed = threading.Condition()
        self._pending: tuple[float, asyncio.AbstractEventLoop, asyncio.Future[None]] | None = None
        self._closed = False
        self._thread: threading.Thread | None = None

    async def sleep_until(self, deadline: float) -> None:
        await self._wake_at(deadline - WAKE_AHEAD)
        while time.monotonic() < deadline:
            await asyncio.sleep(0)

    async def _wake_at(self, deadline: float) -> None:
        if deadline <= time.monotonic():
            return
        loop = asyncio.get_running_loop()
        future: asyncio.Future[None] = loop.create_future()
        with self._changed:
            if self._closed:
                raise RuntimeError("the deadline timer is closed")
            self._pending = (deadline, loop, future)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="deadlines", daemon=True)
                self._thread.start()
            self._changed.notify()
        try:
            await future
        finally:
            with self._changed:
                if self._pending is not None and self._pending[2] is future:
                    self._pending = None

    def _run(self) -> None:
        while True:
            with self._changed:
                while self._pending is None and not self._closed:
                    self._changed.wait()
                if self._closed:
                    return
                assert self._pending is not None
                deadline, loop, future = self._pending
            remaining = deadline - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)
            with self._changed:
                if self._pending is None or self._pending[2] is not future:
                    continue  # cancelled (or replaced) while asleep
                self._pending = None
            with contextlib.suppress(RuntimeError):  # a closed loop: nobody waits any more
                loop.call_soon_threadsafe(_resolve, future, None)

    def close(self) -> None:
        with self._changed:
            self._closed = True
            self._changed.notify()
        if self._thread is not None:
            self._thread.join(timeout=1.0)


class PoseWakeup:
    """Called by the pose source for every sample; :meth:`wait` returns as soon as a
    valid one has arrived since the last call (True), or after ``timeout`` (False).

    ``on_pose`` runs on the loop's thread for a valid pose that finds :meth:`wait`
    waiting, before the waiter wakes: the tick's work up to its hand-off, without the
    hop to the waiting task. A pose that comes while the last is still handled only
    leaves the wake-up set."""

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        on_pose: Callable[[PoseSample], None] | None = None,
    ) -> None:
        self.loop = loop
        self.on_pose = on_pose
        self.owner = threading.get_ident()
        self.arrived = False
        self.waiter: asyncio.Future[bool] | None = None

    def __call__(self, sample: PoseSample) -> None:
        if not sample.valid:
            return
        if threading.get_ident() == self.owner:
            self._arrive(sample)
        else:  # libmotioncapture's thread
            with contextlib.suppress(RuntimeError):  # a closed loop
                self.loop.call_soon_threadsafe(self._arrive, sample)

    def _arrive(self, sample: PoseSample) -> None:
        if self.waiter is not None and not self.waiter.done():
            if self.on_pose is not None:
                self.on_pose(sample)
            self.waiter.set_result(True)
        else:
            self.arrived = True

    async def wait(self, timeout: float) -> bool:
        if self.arrived:
            self.arrived = False
            return True
        self.waiter = self.loop.create_future()
        expiry = self.loop.call_later(timeout, _resolve, self.waiter, False)
        try:
            return await self.waiter
        finally:
            expiry.cancel()
            self.waiter = None


class Rehearsal:
    """Runs ``rehearse`` once a pose period after the last pose, ``lead`` s before the
    next is due, unless that pose comes first (:meth:`cancel`).

    On a virtual machine code that last ran a pose period ago (8 ms) runs several times
    slower than code that ran a millisecond ago: its caches are cold. ``rehearse`` goes
    over the pose's path (decode, frame map, guard, reference, controller) with copies
    whose results nobody reads, so the pose itself then runs warm. One that raises
    ends the rehearsals (``on_failure`` is told); the flight goes on without them."""

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        rehearse: Callable[[], None],
        on_failure: Callable[[Exception], None],
        lead: float = REHEARSAL_LEAD,
    ) -> None:
        self.loop = loop
        self.rehearse = rehearse
        self.on_failure = on_failure
        self.lead = lead
        self.pending: asyncio.TimerHandle | None = None
        self.count = 0
        """Rehearsals run."""
        self.failed = False

    def after_pose(self, received: float, period: float) -> None:
        """Rehearse for the pose due ``period`` s after one received at ``received``
        (monotonic s); not when the period is unknown or the time already past."""
        self.cancel()
        delay = received + period - self.lead - time.monotonic()
        if not self.failed and period > 0 and 0 < delay < period:
            self.pending = self.loop.call_later(delay, self._run)

    def cancel(self) -> None:
        """The pose came (or the flight ends): no rehearsal for it."""
        if self.pending is not None:
            self.pending.cancel()
            self.pending = None

    def _run(self) -> None:
        self.pending = None
        self.count += 1
        try:
            self.rehearse()
        except Exception as err:  # the copies failing must not end the flight
            self.failed = True
            self.on_failure(err)
