"""The console's decisions, as pure functions: banner, health verdicts, loop
statistics, the kill gesture, parameter validation, the sim panel's changes."""

import math
import re

import pytest

from groundctl.console.status import (
    FAN_LEVELS,
    HEARTBEAT_TIMEOUT,
    KillGesture,
    Level,
    LoopStats,
    VehicleStatus,
    disturbance,
    fan_level,
    flight_status,
    link_health,
    mocap_health,
    parse_param_assignment,
)
from groundctl.mission.schema import MissionError
from groundctl.mocap.source import MocapStats

READY = VehicleStatus(True, 0.2, armable=True, local_position_ok=True)
GOOD_MOCAP = (Level.OK, "ok")


def with_(**changes: object) -> VehicleStatus:
    return VehicleStatus(**{**READY.__dict__, **changes})


def test_banner_ready_and_every_not_ready_reason() -> None:
    assert flight_status(READY, GOOD_MOCAP).state == "READY"
    banner = flight_status(with_(armable=False, local_position_ok=False), (Level.BAD, "stale"))
    assert banner.state == "NOT READY" and banner.level is Level.BAD
    assert "pre-arm" in banner.detail and "local position" in banner.detail
    assert "mocap stale" in banner.detail
    assert flight_status(with_(connected=False), None).detail.startswith("not connected")


@pytest.mark.parametrize(
    ("mode", "state"),
    [("OFFBOARD", "OFFBOARD"), ("HOLD", "HOLD"), ("LAND", "LANDING"), ("TAKEOFF", "ARMED")],
)
def test_banner_follows_the_armed_vehicles_mode(mode: str, state: str) -> None:
    flying = with_(armed=True, in_air=True, flight_mode=mode)
    assert flight_status(flying, GOOD_MOCAP).state == state


def test_armed_on_the_ground_is_armed_whatever_the_mode() -> None:
    banner = flight_status(with_(armed=True, flight_mode="HOLD"), GOOD_MOCAP)
    assert (banner.state, banner.detail) == ("ARMED", "on the ground, mode HOLD")


def test_comm_lost_outranks_everything_and_failsafe_outranks_modes() -> None:
    lost = with_(heartbeat_age=HEARTBEAT_TIMEOUT + 0.1, armed=True, failsafe="mocap stale")
    assert flight_status(lost, GOOD_MOCAP).state == "COMM LOST"
    assert flight_status(with_(heartbeat_age=HEARTBEAT_TIMEOUT), GOOD_MOCAP).state == "READY"
    failsafe = with_(armed=True, flight_mode="LAND", failsafe="geofence")
    banner = flight_status(failsafe, GOOD_MOCAP)
    assert (banner.state, banner.detail, banner.level) == ("FAILSAFE", "geofence", Level.BAD)
    # once disarmed the failsafe is over: the banner says why it will not arm instead
    assert flight_status(with_(failsafe="geofence"), GOOD_MOCAP).state == "READY"


def test_yielded_says_who_took_the_vehicle_and_that_groundctl_sends_nothing() -> None:
    taken = with_(armed=True, in_air=True, flight_mode="HOLD",
                  yielded="HOLD by another source at t = 10.0 s")  # fmt: skip
    banner = flight_status(taken, GOOD_MOCAP)
    assert (banner.state, banner.level) == ("YIELDED", Level.BAD)
    assert banner.detail.startswith("HOLD by another source at t = 10.0 s: groundctl sends")
    # after the guard's trip, the guard's cause first, and who took over after it
    after = with_(armed=True, in_air=True, flight_mode="LAND", failsafe="mocap stale",
                  yielded="LAND by another source at t = 6.9 s")  # fmt: skip
    banner = flight_status(after, GOOD_MOCAP)
    assert banner.state == "FAILSAFE" and banner.detail.startswith("mocap stale; then LAND by")
    lost = with_(heartbeat_age=HEARTBEAT_TIMEOUT + 0.1, armed=True, yielded="HOLD by …")
    assert flight_status(lost, GOOD_MOCAP).state == "COMM LOST"
    assert flight_status(with_(yielded="HOLD by …"), GOOD_MOCAP).state == "READY"


def stats(rate: float = 120.0, age: float = 0.004) -> MocapStats:
    return MocapStats(1000, rate, age, 0.0005, 0, 0, 0)


def test_mocap_health() -> None:
    window, timeout = (100.0, 1000.0), 0.3
    assert mocap_health(stats(), window, timeout, True) == (Level.OK, "ok")
    assert mocap_health(stats(age=0.31), window, timeout, True)[0] is Level.BAD
    assert mocap_health(stats(age=math.inf), window, timeout, True)[1] == "stale (no sample)"
    assert mocap_health(stats(), window, timeout, False) == (Level.BAD, "body not tracked")
    level, said = mocap_health(stats(rate=60.0), window, timeout, True)
    assert level is Level.WARN and "60 Hz" in said
    assert mocap_health(None, window, timeout, True)[0] is Level.OFF


def test_link_health() -> None:
    assert link_health(0.3, 0.0) == (Level.OK, "ok")
    assert link_health(1.5, 0.0) == (Level.WARN, "late")
    assert link_health(0.3, 0.2) == (Level.WARN, "lossy")
    assert link_health(HEARTBEAT_TIMEOUT + 0.01, 0.0) == (Level.BAD, "down")
    assert link_health(math.inf, math.nan) == (Level.BAD, "down")


def test_loop_stats_rate_jitter_overruns() -> None:
    loop = LoopStats()
    dt = 0.01
    for i in range(300):  # 3 s at 100 Hz; every 50th tick 25 ms late
        loop.add(i * dt, 0.025 if i % 50 == 0 else 0.0005, dt)
    assert loop.rate() == pytest.approx(100.0, rel=1e-9)
    assert loop.overruns == 6
    assert loop.jitter() == pytest.approx(0.025)  # 6 of 300 = 2 % above p99
    quiet = LoopStats()
    for i in range(300):
        quiet.add(i * dt, 0.0005, dt)
    assert quiet.jitter() == pytest.approx(0.0005) and quiet.overruns == 0


def test_kill_needs_a_second_press_inside_the_window() -> None:
    kill = KillGesture(window=1.0)
    assert not kill.press(10.0)
    assert kill.pending(10.5)
    assert kill.press(10.9)  # fires
    assert not kill.pending(10.95)
    assert not kill.press(20.0)
    assert not kill.press(21.5)  # too late: this press only re-arms it
    assert kill.press(22.0)


def test_param_assignment_is_validated() -> None:
    known = {"MC_ROLLRATE_P": (0.15, False), "SIM_MOCAP_ON": (1.0, True)}
    ranges = {"MC_ROLLRATE_P": (0.01, 0.5)}
    assert parse_param_assignment("mc_rollrate_p = 0.2", known, ranges) == (
        "MC_ROLLRATE_P", 0.2, False,
    )  # fmt: skip
    assert parse_param_assignment("SIM_MOCAP_ON=0", known, ranges) == ("SIM_MOCAP_ON", 0.0, True)
    for text, said in [
        ("MC_ROLLRATE_P", "NAME=VALUE"),
        ("MC_ROLLRATE_Q=1", "no such parameter"),
        ("MC_ROLLRATE_P=abc", "not a number"),
        ("MC_ROLLRATE_P=nan", "finite"),
        ("MC_ROLLRATE_P=0.9", "outside [0.01, 0.5]"),
        ("SIM_MOCAP_ON=0.5", "integer"),
    ]:
        with pytest.raises(ValueError, match=re.escape(said)):
            parse_param_assignment(text, known, ranges)


def test_sim_panel_changes_are_mission_disturbances() -> None:
    wind = disturbance({"wind": [-3.0, 1.0, 0.0]})
    assert wind.params == (("SIM_WIND_N", -3.0), ("SIM_WIND_E", 1.0), ("SIM_WIND_D", 0.0))
    load = disturbance({"payload_length": 0.3, "payload_mass": 0.3})
    assert load.params == (("SIM_PLD_LEN", 0.3), ("SIM_PLD_MASS", 0.3))  # cable first
    assert fan_level(2).params == (("SIM_FAN_N", 0.0), ("SIM_FAN_E", 0.0),
                                   ("SIM_FAN_SPD", FAN_LEVELS[2]))  # fmt: skip
    with pytest.raises(MissionError, match=r"wind N 30 m/s is out of range"):
        disturbance({"wind": [30.0, 0.0, 0.0]})
    with pytest.raises(MissionError, match="fan level"):
        fan_level(4)


def test_a_flight_judging_its_gates_shows_each_with_its_state() -> None:
    gates = (("pose", "pass"), ("frame", "FAIL"), ("battery", "n/a"), ("estimate", "skipped"))
    banner = flight_status(with_(gates=gates), GOOD_MOCAP)
    assert banner.state == "GATES" and banner.level is Level.BAD
    assert banner.detail == "pose ✓  frame ✗  battery –  estimate skipped — waiting on frame"
    passed = flight_status(with_(gates=(("pose", "pass"), ("link", "pass"))), GOOD_MOCAP)
    assert passed.state == "GATES" and passed.level is Level.OK and "arming" in passed.detail
    lost = flight_status(with_(gates=gates, heartbeat_age=HEARTBEAT_TIMEOUT + 1), GOOD_MOCAP)
    assert lost.state == "COMM LOST"  # a silent vehicle outranks the gates
