"""The priority a flight's processes run at, above the machine's other work.

A flight is two real-time programs: the vehicle (a processor of its own; PX4 SITL runs
its tasks at real-time priorities) and groundctl's flight loop, a step per mocap frame.
Starved by other programs on a loaded 2-core machine, sim-bridge fell 100–250 ms behind
real time and the circle lost control; groundctl's loop, beside three busy workers, flew
the ellipse off its prediction. Linux keeps a niceness per thread: every thread is set,
and threads started later inherit their creator's.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path

VEHICLE_NICENESS = -10
"""sim-bridge's: the vehicle's processor comes first."""
FLIGHT_NICENESS = -5
"""groundctl's during a flight: above other programs, below the vehicle it flies."""


def _threads() -> list[int]:
    tasks = Path("/proc/self/task")
    return [int(t.name) for t in tasks.iterdir()] if tasks.is_dir() else [0]


def set_niceness(value: int) -> str | None:
    """Run every thread of this process at niceness ``value``: None, or, when the system
    refuses a raise, why and the fix (the process stays at its priority)."""
    current = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        for thread in _threads():
            with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
                os.setpriority(os.PRIO_PROCESS, thread, value)
    except PermissionError:
        return (
            f"runs at niceness {current}, not {value}: raising it needs root, CAP_SYS_NICE "
            f"or a nice limit for the user (/etc/security/limits.conf: USER - nice {value}); "
            "other programs loading the cores can make it fall behind real time"
        )
    return None


@contextlib.contextmanager
def raised_priority(value: int, tell: Callable[[str], None]) -> Iterator[None]:
    """Every thread at niceness ``value`` for the block (``tell`` says which, or why
    not), then each back at its own (a thread started in the block: at the process's)."""
    before = os.getpriority(os.PRIO_PROCESS, 0)
    if value >= before:
        tell(f"priority: niceness {before}")
        yield
        return
    kept = {thread: os.getpriority(os.PRIO_PROCESS, thread) for thread in _threads()}
    refused = set_niceness(value)
    tell(f"priority: {refused}" if refused else f"priority: niceness {value}")
    try:
        yield
    finally:
        if refused is None:  # lowering a priority is always allowed
            for thread in _threads():
                with contextlib.suppress(ProcessLookupError):
                    os.setpriority(os.PRIO_PROCESS, thread, kept.get(thread, before))
