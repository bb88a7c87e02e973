"""The gates before arming, exactly: every frame mistake a lab makes (the up axis, the
world's yaw) traced back to the option that undoes it, from the mocap's pose against the
vehicle's own attitude and position; each gate's refusal; the core's wait and hold; the
vehicle's estimate watched against the mocap in flight."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from groundctl.control.rotations import quat_from_euler
from groundctl.flight.core import FlightCore, FlightPlan, Phase, VehicleStatus
from groundctl.flight.gates import (
    GateSettings,
    GateView,
    VehicleHealth,
    attitude_difference,
    frame_fix,
    judge,
)
from groundctl.mission.schema import GuardLimits
from groundctl.mocap.source import PoseSample
from labspec.frames import WORLDS, FrameConvention
from tests.flight.test_core import HOVER, MODEL, RATE, Flight, make_controller, parse_mission

HEALTHY = VehicleHealth(True, True, None, 0.9, None)
GUARD = GuardLimits()


def seen_as(truth_p, truth_q, streamed: FrameConvention, read: FrameConvention) -> PoseSample:
    """What groundctl decodes when the mocap streams ``streamed`` and it reads ``read``."""
    raw_p, raw_q = streamed.from_ned(np.asarray(truth_p, float), truth_q)
    p, q = read.to_ned(raw_p, raw_q)
    return PoseSample("v", p, q, np.zeros(3), True, 0.0)


def view(mocap: PoseSample, attitude, estimate, health=HEALTHY, **extra) -> GateView:
    values = dict(
        now=0.0,
        mocap=mocap,
        pose=mocap,
        estimate=estimate,
        attitude=attitude,
        health=health,
        pose_rate=120.0,
        intervals=[1 / 120] * 20,
        link_age=0.01,
    )
    return GateView(**(values | extra))  # type: ignore[arg-type]


TRUTH_P = (1.2, -0.8, -0.05)
TRUTH_Q = quat_from_euler(math.radians(1.0), math.radians(-0.5), math.radians(30.0))


@pytest.mark.parametrize("streamed", list(WORLDS))
@pytest.mark.parametrize("read", list(WORLDS))
def test_an_up_axis_or_handedness_mistake_is_traced_to_the_convention_that_undoes_it(
    streamed: str, read: str
) -> None:
    truth = FrameConvention(streamed)
    mocap = seen_as(TRUTH_P, TRUTH_Q, truth, FrameConvention(read))
    settings = GateSettings(FrameConvention(read), True)
    gate = judge(view(mocap, TRUTH_Q, np.array(TRUTH_P)), GUARD, settings)[4]
    assert gate.name == "frame" and gate.state == ("pass" if streamed == read else "FAIL")
    if streamed == read:
        return
    fix = frame_fix(FrameConvention(read), mocap, TRUTH_Q, np.array(TRUTH_P))
    assert fix is not None and gate.text.endswith(f"fix: {fix.option}")
    fixed = seen_as(TRUTH_P, TRUTH_Q, truth, FrameConvention(fix.name, math.radians(fix.yaw_deg)))
    assert attitude_difference(fixed.attitude, TRUTH_Q).ok
    np.testing.assert_allclose(fixed.position, TRUTH_P, atol=1e-9)


@pytest.mark.parametrize("yaw", [90.0, -90.0, 180.0, 37.0])
def test_a_world_turned_about_down_is_found_to_the_degree(yaw: float) -> None:
    truth = FrameConvention("motive-y-up", math.radians(yaw))
    mocap = seen_as(TRUTH_P, TRUTH_Q, truth, FrameConvention())
    gates = {g.name: g for g in judge(view(mocap, TRUTH_Q, np.array(TRUTH_P)), GUARD,
                                      GateSettings(FrameConvention(), True))}  # fmt: skip
    assert gates["frame"].state == "FAIL"
    said = re.search(r"fix: --mocap-frame motive-y-up --mocap-yaw (-?\d+)$", gates["frame"].text)
    assert said is not None and (int(said.group(1)) - yaw) % 360 == 0
    assert "the mocap frame" in gates["estimate"].text  # the position's mismatch, same cause


def test_a_matching_set_up_passes_every_gate() -> None:
    mocap = seen_as(TRUTH_P, TRUTH_Q, FrameConvention(), FrameConvention())
    estimate = np.array(TRUTH_P) + 0.01
    gates = judge(
        view(mocap, TRUTH_Q, estimate), GUARD, GateSettings(FrameConvention(), True, True)
    )
    assert [g.state for g in gates] == ["pass"] * 9, [g.line for g in gates]


@pytest.mark.parametrize(
    ("offset", "cause"),
    [((3.0, 0.0, 0.0), "not fusing the forwarded vision"),
     ((0.0, 0.0, 489.0), "global origin moved")],
)  # fmt: skip
def test_an_estimate_off_the_mocap_is_refused_with_its_likely_cause(offset, cause) -> None:
    mocap = seen_as(TRUTH_P, TRUTH_Q, FrameConvention(), FrameConvention())
    estimate = np.array(TRUTH_P) + offset
    gates = {g.name: g for g in judge(view(mocap, TRUTH_Q, estimate), GUARD,
                                      GateSettings(FrameConvention(), True, True))}  # fmt: skip
    assert gates["frame"].state == "pass"  # no frame moves a point 3 m: not the frame
    assert gates["estimate"].state == "FAIL" and cause in gates["estimate"].text
    distance = float(np.linalg.norm(offset))
    assert f"({distance:.3f} m, limit 0.05)" in gates["estimate"].text


def test_a_tilted_rigid_body_is_no_frame_at_all() -> None:
    mocap = seen_as(TRUTH_P, TRUTH_Q, FrameConvention(), FrameConvention())
    tilted = quat_from_euler(math.radians(8.0), 0.0, math.radians(30.0))
    gates = {g.name: g for g in judge(view(mocap, tilted, None), GUARD,
                                      GateSettings(FrameConvention(), True))}  # fmt: skip
    assert gates["frame"].state == "FAIL" and "no mocap frame explains it" in gates["frame"].text
    assert "roll -7.0°" in gates["frame"].text


@pytest.mark.parametrize(
    ("health", "gate", "said"),
    [
        (VehicleHealth(False, True, "horizontal position unstable"), "px4",
         "'Preflight Fail: horizontal position unstable'"),
        (VehicleHealth(False, True), "px4", "no reason heard yet"),
        (VehicleHealth(True, False), "vision", "no valid local position"),
        (VehicleHealth(True, True, vision=False), "vision", "vision unhealthy"),
        (VehicleHealth(True, True, battery=0.2), "battery", "20% left (limit 30%)"),
    ],
)  # fmt: skip
def test_what_the_vehicle_says_of_itself_is_a_gate(health, gate, said) -> None:
    mocap = seen_as(TRUTH_P, TRUTH_Q, FrameConvention(), FrameConvention())
    gates = {g.name: g for g in judge(view(mocap, TRUTH_Q, np.array(TRUTH_P), health), GUARD,
                                      GateSettings(FrameConvention(), True, True))}  # fmt: skip
    assert [g.name for g in gates.values() if g.state == "FAIL"] == [gate]
    assert said in gates[gate].text
    skipped = judge(view(mocap, TRUTH_Q, np.array(TRUTH_P), health), GUARD,
                    GateSettings(FrameConvention(), True, True, frozenset({gate})))  # fmt: skip
    assert {g.name: g.state for g in skipped}[gate] == "skipped"


def test_a_bursty_stream_fails_the_rate_gate() -> None:
    mocap = seen_as(TRUTH_P, TRUTH_Q, FrameConvention(), FrameConvention())
    bursts = [0.001, 0.001, 0.048] * 7  # the mean rate right, the frames in threes
    gates = {g.name: g for g in judge(view(mocap, None, None, pose_rate=60.0, intervals=bursts),
                                      GUARD, GateSettings(FrameConvention(), True))}  # fmt: skip
    assert gates["mocap-rate"].state == "FAIL" and "jitter" in gates["mocap-rate"].text
    slow = judge(
        view(mocap, None, None, pose_rate=30.0), GUARD, GateSettings(FrameConvention(), True)
    )
    assert "30 Hz outside [60, 1000]" in {g.name: g for g in slow}["mocap-rate"].text


def core_with(settings: GateSettings) -> FlightCore:
    mission = parse_mission(HOVER.format(extra=""), "<test>")
    plan = FlightPlan.for_mission(mission, RATE, MODEL.hover_thrust, gates=settings)
    return FlightCore(plan, make_controller("cfo-mcpcc", MODEL, 1.0 / RATE))


def level_pose(now: float, position=(0.0, 0.0, 0.0)) -> PoseSample:
    return PoseSample("v", np.array(position), np.array([1.0, 0, 0, 0]), np.zeros(3), True, now)


def test_a_failing_gate_has_the_wait_to_pass_and_all_must_hold_before_arming() -> None:
    core = core_with(GateSettings(FrameConvention(), True, True, wait=3.0, hold=1.0))
    level = np.array([1.0, 0, 0, 0])
    waiting = VehicleHealth(False, True, "horizontal position unstable")
    now, armed_at = 0.0, None
    for step in range(500):  # 5 s at 100 Hz: PX4's check clears after 2 s
        now = step / RATE
        health = waiting if now < 2.0 else HEALTHY
        status = VehicleStatus(False, "HOLD", False, 0.01, level, np.zeros(3), health)
        acts = core.tick(now, level_pose(now), 120.0, status)
        if any(c.kind == "arm" for c in acts.commands):
            armed_at = now
            break
    assert armed_at == pytest.approx(3.0, abs=0.02)  # 2 s failing, then 1 s of passing
    refused = core_with(GateSettings(FrameConvention(), True, True, wait=3.0, hold=1.0))
    for step in range(400):
        now = step / RATE
        status = VehicleStatus(False, "HOLD", False, 0.01, level, np.zeros(3), waiting)
        refused.tick(now, level_pose(now), 120.0, status)
        if refused.finished:
            break
    assert refused.phase == Phase.REFUSED and now == pytest.approx(3.0, abs=0.02)
    assert refused.outcome.reason.startswith("gate px4: FAIL")


def test_the_estimate_is_watched_against_the_mocap_in_flight() -> None:
    flight = Flight()
    flight.core.plan = FlightPlan.for_mission(
        parse_mission(HOVER.format(extra=""), "<test>"), RATE, MODEL.hover_thrust,
        gates=GateSettings(None, True, True),  # no frame to judge: the helper's pose is 1 m up
    )  # fmt: skip
    flight.airborne_mission()
    core, now = flight.core, flight.now
    up = np.array([0.0, 0.0, -1.0])
    events: list[str] = []
    for offset in [0.0] * 10 + [0.3] * 10 + [0.7]:
        now += 1.0 / RATE
        status = VehicleStatus(
            True, "OFFBOARD", True, 0.0, None, up + np.array([offset, 0.0, 0.0]), None
        )
        acts = core.tick(now, PoseSample("v", up, np.array([1.0, 0, 0, 0]), np.zeros(3), True,
                                         now), RATE, status, now)  # fmt: skip
        events += acts.events
        core.settle()
    assert any("estimate jumped N, E, D = +0.30, +0.00, +0.00 m" in e for e in events)
    assert core.phase == Phase.FAILSAFE
    assert core.outcome.reason == "the vehicle's estimate is 0.70 m from the mocap (limit 0.5)"


def test_a_landed_vehicle_shows_the_up_axis_even_on_an_estimate_fused_from_the_mocap() -> None:
    """Level, nose along the mocap's X: a Z-up stream read as Y up looks level too; off
    the origin it puts the landed vehicle below the floor — and PX4's estimate, fused
    from that very mocap, agrees with it, so only the floor tells."""
    level = quat_from_euler(0.0, 0.0, 0.0)
    standing = (1.5, 1.0, 0.0)
    mocap = seen_as(standing, level, FrameConvention("z-up-flu"), FrameConvention())
    fused = mocap.position.copy()
    settings = GateSettings(FrameConvention(), True, True)
    gates = {g.name: g for g in judge(view(mocap, level, fused, landed=True), GUARD, settings)}
    assert gates["frame"].state == "FAIL" and gates["estimate"].state == "pass"
    assert "1.00 m above the mocap's floor" in gates["frame"].text.replace("-1.00", "1.00")
    assert gates["frame"].text.endswith("fix: --mocap-frame z-up-flu")
    raised = seen_as((1.5, 1.0, -0.8), level, FrameConvention(), FrameConvention())
    plane = {g.name: g for g in judge(view(raised, level, raised.position, landed=True), GUARD,
                                      settings)}  # fmt: skip
    assert plane["frame"].state == "FAIL" and "ground plane" in plane["frame"].text
