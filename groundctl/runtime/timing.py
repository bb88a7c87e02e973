"""When the control loop runs: precisely at fixed deadlines, or the moment a new pose
arrives.

asyncio's own timers are not precise enough for a 100 Hz loop: the event loop waits in
``epoll`` with its timeout rounded up to the millisecond, so a bare ``asyncio.sleep``
deadline loop runs 1–1.5 ms late at the median. :class:`DeadlineTimer` sleeps in a
thread (``nanosleep``) and wakes the loop through its self-pipe, which ``epoll`` answers
at once, a little ahead of the deadline. :class:`PoseTicks` runs a tick inside the pose
source's own callback, on the event loop (a pose decoded on another thread hops over
first).
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

from groundctl.mocap.source import PoseSample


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


class PoseTicks:
    """The pose source's listener: ``on_pose`` runs for every valid pose the moment it
    arrives, on the loop's thread, with nothing between the datagram and the tick; an
    exception there is kept and raised by :meth:`wait`. :meth:`wait` returns True once a
    pose has come since the last call, False after ``timeout`` without one."""

    def __init__(
        self, loop: asyncio.AbstractEventLoop, on_pose: Callable[[PoseSample], None]
    ) -> None:
        self.loop = loop
        self.on_pose = on_pose
        self.owner = threading.get_ident()
        self.arrived = False
        self.failure: Exception | None = None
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
        if self.failure is None:
            try:
                self.on_pose(sample)
            except Exception as err:  # raised in the flight's task, where it is handled
                self.failure = err
        self.arrived = True
        if self.waiter is not None:
            _resolve(self.waiter, True)

    async def wait(self, timeout: float) -> bool:
        if not self.arrived and self.failure is None:
            self.waiter = self.loop.create_future()
            expiry = self.loop.call_later(timeout, _resolve, self.waiter, False)
            try:
                await self.waiter
            finally:
                expiry.cancel()
                self.waiter = None
        if self.failure is not None:
            raise self.failure
        came, self.arrived = self.arrived, False
        return came
