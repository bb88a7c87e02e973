"""A flight's priority (labspec.priority): every thread raised for the flight and each put
back after it, or, where the system refuses, the refusal said with its fix."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import threading
from pathlib import Path

from labspec.priority import FLIGHT_NICENESS, raised_priority

DROP_SYS_NICE = ["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice"]
"""A command's prefix that runs it without CAP_SYS_NICE (with :func:`no_nice_limit`)."""


def no_nice_limit() -> None:
    """preexec_fn: no nice limit either, so no raise is allowed but by capability."""
    resource.setrlimit(resource.RLIMIT_NICE, (0, 0))


def may_raise_priority(value: int = FLIGHT_NICENESS) -> bool:
    """Whether this process may lower its niceness to ``value``: CAP_SYS_NICE (bit 23 of
    its effective capabilities, which root has) or a nice limit of ``20 - value``."""
    status = Path("/proc/self/status").read_text()
    effective = int(
        next(line.split()[1] for line in status.splitlines() if line.startswith("CapEff")), 16
    )
    soft, _ = resource.getrlimit(resource.RLIMIT_NICE)
    return bool(effective >> 23 & 1) or soft == resource.RLIM_INFINITY or soft >= 20 - value


def niceness(pid: int) -> set[int]:
    """The niceness of every thread of process ``pid`` (field 19 of its stat)."""
    return {
        int(stat.read_text().rsplit(")", 1)[1].split()[16])
        for stat in Path(f"/proc/{pid}/task").glob("*/stat")
    }


def _thread_niceness(tid: int) -> int:
    return int(Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()[16])


def test_a_flight_raises_every_thread_and_puts_each_back_after_it() -> None:
    own = os.getpriority(os.PRIO_PROCESS, 0)
    ready, done = threading.Event(), threading.Event()
    helper: list[int] = []

    def lower_then_wait() -> None:  # a thread of the process at a niceness of its own
        helper.append(threading.get_native_id())
        os.setpriority(os.PRIO_PROCESS, helper[0], own + 3)
        ready.set()
        done.wait(30)

    thread = threading.Thread(target=lower_then_wait)
    thread.start()
    ready.wait(30)
    said: list[str] = []
    started: list[int] = []
    try:
        with raised_priority(FLIGHT_NICENESS, said.append):
            inside = niceness(os.getpid())
            starter = threading.Thread(target=lambda: started.append(os.nice(0)))
            starter.start()
            starter.join()
        after = niceness(os.getpid())
        helper_after = _thread_niceness(helper[0])
    finally:
        done.set()
        thread.join()
    if may_raise_priority():
        assert said == [f"priority: niceness {FLIGHT_NICENESS}"]
        assert inside == {FLIGHT_NICENESS} and started == [FLIGHT_NICENESS]
    else:
        (line,) = said
        assert f"runs at niceness {own}, not {FLIGHT_NICENESS}: raising it needs root" in line
        assert "limits.conf" in line and inside == {own, own + 3}
    assert os.getpriority(os.PRIO_PROCESS, 0) == own and helper_after == own + 3
    assert after == {own, own + 3}


def test_a_process_already_above_the_flights_priority_stays_there() -> None:
    said: list[str] = []
    with raised_priority(os.getpriority(os.PRIO_PROCESS, 0) + 2, said.append):
        inside = os.getpriority(os.PRIO_PROCESS, 0)
    assert said == [f"priority: niceness {inside}"]
    assert os.getpriority(os.PRIO_PROCESS, 0) == inside


def test_a_refused_raise_is_said_with_its_fix_and_the_flight_goes_on() -> None:
    script = (
        "import os\n"
        "from labspec.priority import raised_priority\n"
        "said = []\n"
        "with raised_priority(-5, said.append):\n"
        "    inside = os.getpriority(os.PRIO_PROCESS, 0)\n"
        "print(said[0]); print('inside', inside)\n"
    )
    command = [*(DROP_SYS_NICE if may_raise_priority() else []), sys.executable, "-c", script]
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=60, preexec_fn=no_nice_limit
    )
    own = os.getpriority(os.PRIO_PROCESS, 0)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        f"priority: runs at niceness {own}, not -5: raising it needs root, CAP_SYS_NICE or a "
        "nice limit for the user (/etc/security/limits.conf: USER - nice -5); other programs "
        "loading the cores can make it fall behind real time",
        f"inside {own}",
    ]
