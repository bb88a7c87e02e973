"""How the control loop is driven: the deadline timer, the pose wake-up, the choice of
tick mode and the step bound (precision is measured in ``groundctl bench --latency``)."""

from __future__ import annotations

import asyncio
import math
import threading
import time

import numpy as np
import pytest

from groundctl.control.observers import CFO2
from groundctl.control.poles import euler_step_bound
from groundctl.control.registry import make_controller
from groundctl.control.types import ConfigError
from groundctl.mocap.source import PoseSample, PoseTracker
from groundctl.runtime.flight import FlightOptions, tick_mode
from groundctl.runtime.timing import DeadlineTimer, PoseWakeup, Rehearsal
from labspec.vehicle import load_vehicle


def pose(valid: bool = True) -> PoseSample:
    return PoseSample("v", np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), valid, 0.0)


def test_the_timer_never_returns_before_its_deadline_and_survives_a_cancelled_wait() -> None:
    async def scenario() -> list[float]:
        timer = DeadlineTimer()
        early = []
        try:
            for _ in range(20):
                deadline = time.monotonic() + 0.003
                await timer.sleep_until(deadline)
                early.append(deadline - time.monotonic())
            waiting = asyncio.ensure_future(timer.sleep_until(time.monotonic() + 0.05))
            await asyncio.sleep(0.005)
            waiting.cancel()  # the thread must not resolve it later, nor stop serving
            with pytest.raises(asyncio.CancelledError):
                await waiting
            deadline = time.monotonic() + 0.01
            await timer.sleep_until(deadline)
            early.append(deadline - time.monotonic())
            await timer.sleep_until(time.monotonic() - 1.0)  # a past deadline: at once
        finally:
            timer.close()
        assert timer._thread is not None and not timer._thread.is_alive()
        return early

    assert max(asyncio.run(scenario())) <= 0.0


def test_a_closed_timer_refuses_to_wait() -> None:
    async def scenario() -> None:
        timer = DeadlineTimer()
        timer.close()
        with pytest.raises(RuntimeError, match="closed"):
            await timer.sleep_until(time.monotonic() + 1.0)

    asyncio.run(scenario())


def test_the_wakeup_answers_valid_poses_from_the_loop_and_from_another_thread() -> None:
    async def scenario() -> tuple[bool, bool, bool, bool]:
        wakeup = PoseWakeup(asyncio.get_running_loop())
        tracker = PoseTracker("v")
        unsubscribe = tracker.subscribe(wakeup)
        wakeup(pose(valid=False))  # an occluded frame: nothing to step on
        occluded = await wakeup.wait(0.02)
        tracker.add(np.zeros(3), np.array([1.0, 0, 0, 0]), True)  # before anyone waits
        earlier = await wakeup.wait(0.02)
        threading.Timer(
            0.01, lambda: tracker.add(np.zeros(3), np.array([1.0, 0, 0, 0]), True)
        ).start()
        from_thread = await wakeup.wait(1.0)
        unsubscribe()
        tracker.add(np.zeros(3), np.array([1.0, 0, 0, 0]), True)
        after_unsubscribe = await wakeup.wait(0.02)
        return occluded, earlier, from_thread, after_unsubscribe

    assert asyncio.run(scenario()) == (False, True, True, False)


def test_the_pose_hook_runs_before_the_waiter_wakes_and_only_when_it_waits() -> None:
    """The tick on mocap hands its setpoint off in ``on_pose``, inside the pose's own
    callback: it must run before the waiting task resumes, on the loop's thread, and not
    for a pose that finds the last one still being handled (the task steps on that)."""

    async def scenario() -> tuple[list[tuple[str, bool]], bool, bool, bool]:
        seen: list[tuple[str, bool]] = []
        owner = threading.get_ident()

        def on_pose(sample: PoseSample) -> None:
            seen.append(("hook", threading.get_ident() == owner))

        wakeup = PoseWakeup(asyncio.get_running_loop(), on_pose)
        tracker = PoseTracker("v")
        tracker.subscribe(wakeup)
        tracker.add(np.zeros(3), np.array([1.0, 0, 0, 0]), True)  # nobody waits: no hook
        waited = await wakeup.wait(0.02)
        seen.append(("task", True))
        threading.Timer(
            0.01, lambda: tracker.add(np.zeros(3), np.array([1.0, 0, 0, 0]), True)
        ).start()
        from_thread = await wakeup.wait(1.0)
        seen.append(("task", True))
        wakeup(pose(valid=False))
        occluded = await wakeup.wait(0.02)
        return seen, waited, from_thread, occluded

    seen, waited, from_thread, occluded = asyncio.run(scenario())
    assert (waited, from_thread, occluded) == (True, True, False)
    assert seen == [("task", True), ("hook", True), ("task", True)]


def test_a_rehearsal_runs_once_before_the_next_pose_is_due_unless_that_pose_comes_first():
    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        ran: list[float] = []
        failures: list[Exception] = []
        rehearsal = Rehearsal(loop, lambda: ran.append(time.monotonic()), failures.append,
                              lead=0.004)  # fmt: skip

        async def settled() -> None:  # however loaded the machine: until nothing is pending
            for _ in range(1000):
                if rehearsal.pending is None:
                    return
                await asyncio.sleep(0.002)

        received = time.monotonic()
        rehearsal.after_pose(received, 0.02)
        await settled()
        assert len(ran) == 1 and rehearsal.count == 1
        assert ran[0] >= received + 0.02 - 0.004  # not before it is due
        rehearsal.after_pose(time.monotonic(), 0.5)
        rehearsal.cancel()  # the pose came first
        rehearsal.after_pose(time.monotonic(), 0.02)
        rehearsal.after_pose(time.monotonic(), 0.02)  # a second pose replaces the first's
        await settled()
        assert len(ran) == 2
        for when, period in ((time.monotonic() - 1.0, 0.02), (time.monotonic(), 0.0)):
            rehearsal.after_pose(when, period)  # due in the past, or no pose rate yet
            assert rehearsal.pending is None
        assert failures == []

    asyncio.run(scenario())


def test_a_rehearsal_that_raises_ends_the_rehearsals_not_the_flight() -> None:
    async def scenario() -> None:
        calls: list[int] = []
        failures: list[Exception] = []

        def broken() -> None:
            calls.append(1)
            raise ValueError("copy broke")

        rehearsal = Rehearsal(asyncio.get_running_loop(), broken, failures.append, lead=0.001)
        rehearsal.after_pose(time.monotonic(), 0.01)
        while rehearsal.pending is not None:
            await asyncio.sleep(0.002)
        rehearsal.after_pose(time.monotonic(), 0.01)
        assert rehearsal.pending is None
        assert calls == [1] and [str(f) for f in failures] == ["copy broke"]

    asyncio.run(scenario())


@pytest.mark.parametrize(
    ("requested", "source", "onboard", "controller_hz", "pose_hz", "mode", "why"),
    [
        ("auto", "mocap", False, 100.0, 120.0, "mocap", "a new pose at 120 Hz"),
        ("auto", "mocap", False, 250.0, 120.0, "fixed", "faster than the 120 Hz pose stream"),
        ("auto", "telemetry", False, 100.0, 30.0, "fixed", "telemetry"),
        ("auto", "mocap", True, 100.0, 120.0, "fixed", "streams the reference"),
        ("auto", "mocap", False, 100.0, 0.0, "fixed", "no pose rate"),
        ("fixed", "mocap", False, 100.0, 120.0, "fixed", "asked for"),
        ("mocap", "mocap", False, 250.0, 120.0, "mocap", "asked for"),
    ],
)
def test_the_tick_mode_and_why(requested, source, onboard, controller_hz, pose_hz, mode, why):
    got, reason = tick_mode(requested, source, onboard, controller_hz, pose_hz)
    assert got == mode and why in reason


def test_ticking_on_mocap_needs_mocap_and_a_controller_of_ours() -> None:
    with pytest.raises(ConfigError, match="needs mocap"):
        FlightOptions(position_source="telemetry", tick="mocap")
    with pytest.raises(ConfigError, match="tick must be one of"):
        FlightOptions(tick="sometimes")
    with pytest.raises(ConfigError, match="fixed rate"):
        tick_mode("mocap", "mocap", True, 100.0, 120.0)
    with pytest.raises(ConfigError, match="no pose rate"):
        tick_mode("mocap", "mocap", False, 100.0, 0.0)


def test_the_step_bound_is_the_tightest_euler_bound_a_controller_holds() -> None:
    # CFO2 with poles −ω and −γω (real): forward Euler needs |p|·dt < 2
    observer = CFO2(np.array([10.0, 10.0, 10.0]), 0.01, gamma=3.0)
    assert euler_step_bound(observer) == pytest.approx(2.0 / 30.0)
    model = load_vehicle("standard").known_model()
    for name in ("cfo-mcpcc", "ieso-mcpcc", "ladrc", "nlmpc"):
        controller = make_controller(name, model, 1.0 / 120.0)
        bound = euler_step_bound(controller)
        blocks = [v for v in vars(controller).values() if hasattr(v, "max_dt")]
        assert blocks and bound == min(b.max_dt for b in blocks)
        assert 1.0 / 120.0 < bound < math.inf
    assert euler_step_bound(make_controller("px4-pid", model, 0.01)) == math.inf
