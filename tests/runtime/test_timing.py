"""How the control loop is driven: the deadline timer, the pose ticks, the choice of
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
from groundctl.runtime.timing import DeadlineTimer, PoseTicks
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


def test_pose_ticks_run_in_the_poses_own_callback_on_the_loops_thread() -> None:
    """A valid pose runs the tick at once, on the loop's thread (one from another thread
    hops over first); an occluded one does not; ``wait`` says whether one came."""

    async def scenario() -> tuple[list[bool], bool, bool, bool, bool]:
        owner = threading.get_ident()
        on_loop: list[bool] = []
        ticks = PoseTicks(asyncio.get_running_loop(), lambda s: on_loop.append(
            threading.get_ident() == owner))  # fmt: skip
        tracker = PoseTracker("v")
        unsubscribe = tracker.subscribe(ticks)
        ticks(pose(valid=False))  # an occluded frame: nothing to step on
        occluded = await ticks.wait(0.02)
        tracker.add(np.zeros(3), np.array([1.0, 0, 0, 0]), True)  # before anyone waits
        earlier = await ticks.wait(0.02)
        threading.Timer(
            0.01, lambda: tracker.add(np.zeros(3), np.array([1.0, 0, 0, 0]), True)
        ).start()
        from_thread = await ticks.wait(1.0)
        unsubscribe()
        tracker.add(np.zeros(3), np.array([1.0, 0, 0, 0]), True)
        after_unsubscribe = await ticks.wait(0.02)
        return on_loop, occluded, earlier, from_thread, after_unsubscribe

    on_loop, *came = asyncio.run(scenario())
    assert came == [False, True, True, False]
    assert on_loop == [True, True]


def test_a_tick_that_raises_is_raised_by_the_wait_and_no_tick_runs_after_it() -> None:
    async def scenario() -> tuple[list[int], str]:
        calls: list[int] = []

        def broken(sample: PoseSample) -> None:
            calls.append(1)
            raise ValueError("tick broke")

        ticks = PoseTicks(asyncio.get_running_loop(), broken)
        ticks(pose())
        ticks(pose())
        with pytest.raises(ValueError) as raised:
            await ticks.wait(0.1)
        return calls, str(raised.value)

    assert asyncio.run(scenario()) == ([1], "tick broke")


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
