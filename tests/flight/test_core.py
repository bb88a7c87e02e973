"""The flight core's state machine, fed what a vehicle and a pose source would tell it:
every phase and its cause, the guard's hold-then-land, the operator's abort and kill, and
who is in charge (yielding to any mode change or disarm groundctl did not ask for)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundctl.control.registry import make_controller
from groundctl.control.types import ConfigError, KnownModel
from groundctl.flight.authority import CONFIRM
from groundctl.flight.core import (
    ARM_RETRY,
    LAND_RETRY,
    Actions,
    FlightCore,
    FlightPlan,
    Phase,
    VehicleStatus,
)
from groundctl.mission.schema import MissionError, parse_mission
from groundctl.mocap.source import PoseSample

MODEL = KnownModel(mass=2.125, max_thrust=46.3)
RATE = 100.0
HOVER = """
[mission]
name = "hover"
[controller]
name = "cfo-mcpcc"
[[segment]]
type = "takeoff"
altitude = 1.0
[[segment]]
type = "hover"
duration = 10.0
[[segment]]
type = "land"
[guard]
land_after_hold = 2.0
{extra}
"""
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def pose(now: float, position=(0.0, 0.0, -1.0), valid: bool = True) -> PoseSample:
    return PoseSample("v", np.array(position, float), LEVEL, np.zeros(3), valid, now)


class Flight:
    """A core and the inputs a loopback vehicle would give it: commands are accepted
    (unless told otherwise), and the mode they ask for shows at once."""

    def __init__(self, extra: str = "", **plan: object) -> None:
        mission = parse_mission(HOVER.format(extra=extra), "<test>")
        self.core = FlightCore(
            FlightPlan.for_mission(mission, RATE, MODEL.hover_thrust, **plan),
            make_controller("cfo-mcpcc", MODEL, 1.0 / RATE),
        )
        self.now = 0.0
        self.status = VehicleStatus(False, "HOLD", False, 0.0)
        self.sent: list[object] = []
        """Every setpoint, command and release the core asked for, in order."""
        self.events: list[str] = []
        self.refuse: dict[str, str] = {}
        """Command kind → the result the vehicle answers it with."""
        self.silent: set[str] = set()
        """Command kinds the vehicle never answers."""

    def carry_out(self, acts: Actions) -> Actions:
        self.events += acts.events
        if acts.setpoint is not None:
            self.sent.append(acts.setpoint)
        if acts.release:
            self.sent.append("release")
        for command in acts.commands:
            self.sent.append(command.kind)
            if command.kind in self.silent:
                continue
            result = self.refuse.get(command.kind, "SUCCESS")
            ok = result == "SUCCESS"
            if ok:
                self.vehicle_does(command.kind)
            self.carry_out(self.core.answered(command, ok, result, self.now))
        self.core.settle()
        return acts

    def vehicle_does(self, kind: str) -> None:
        s = self.status
        if kind == "arm":
            self.status = VehicleStatus(True, s.mode, s.in_air, 0.0)
        elif kind in ("offboard", "hold", "land"):
            mode = {"offboard": "OFFBOARD", "hold": "HOLD", "land": "LAND"}[kind]
            self.status = VehicleStatus(s.armed, mode, s.in_air, 0.0)
        elif kind == "kill":
            self.status = VehicleStatus(False, s.mode, s.in_air, 0.0)

    def tick(self, seconds: float = 0.0, position=(0.0, 0.0, -1.0)) -> Actions:
        """Advance ``seconds`` in ticks at RATE, a fresh pose each."""
        acts = Actions()
        for _ in range(max(1, round(seconds * RATE))):
            self.now += 1.0 / RATE
            acts = self.carry_out(
                self.core.tick(self.now, pose(self.now, position), RATE, self.status, self.now)
            )
        return acts

    def becomes(self, **change: object) -> Actions:
        """The vehicle's status changes (telemetry), by another's doing."""
        values = {k: getattr(self.status, k) for k in ("armed", "mode", "in_air", "link_age")}
        self.status = VehicleStatus(**(values | change))  # type: ignore[arg-type]
        return self.carry_out(self.core.observe(self.now, self.status))

    def airborne_mission(self) -> None:
        """Armed, OFFBOARD, flying the mission in the air."""
        self.tick()
        assert self.core.phase == Phase.MISSION
        self.becomes(in_air=True)
        self.tick(5.0)


def test_a_flight_goes_through_every_phase_each_with_its_cause() -> None:
    flight = Flight()
    flight.tick()
    assert flight.core.phase == Phase.MISSION and flight.status.mode == "OFFBOARD"
    assert flight.sent[:3] == [flight.sent[0], "arm", "offboard"]  # stand-by first
    assert flight.sent[0].thrust == 0.0  # on the ground: nothing lifts it before OFFBOARD
    flight.becomes(in_air=True)
    rows = [flight.tick().row for _ in range(100)]
    assert all(r is not None and r.setpoint is not None and not r.tripped for r in rows)
    assert rows[-1].t == pytest.approx(flight.now - flight.core.began)
    flight.tick(flight.core.trajectory.duration)  # to the end of the trajectory
    # Hold, then Land once Hold is answered: PX4 returns to Land's mode when disarmed
    assert flight.core.phase == Phase.LANDING and flight.sent[-3:] == ["release", "hold", "land"]
    flight.becomes(armed=False, in_air=False)  # PX4 lands and disarms by itself
    assert flight.core.phase == Phase.LANDED and flight.core.finished
    assert flight.core.outcome.kind == "completed" and flight.core.outcome.summary == "completed"
    assert [e.partition(":")[0] for e in flight.events] == [
        "preflight → arming", "arming → offboard", "offboard → mission", "mission → landing",
        "landing → landed",
    ]  # fmt: skip
    assert "trajectory complete: landing" in flight.events[3]


@pytest.mark.parametrize(
    ("position", "valid", "extra", "said"),
    [
        ((0.0, 0.0, -1.0), False, "", "no valid pose"),
        ((6.0, 0.0, 0.0), True, "", "gate geofence: FAIL"),
        ((4.8, 0.0, 0.0), True, "geofence_max = [5.0, 5.0, 0.5]\n", "leaves the guard's limits"),
    ],
)
def test_a_gate_that_fails_refuses_the_flight_before_arming(position, valid, extra, said) -> None:
    flight = Flight()
    if extra:  # a reference that leaves the fence from where the vehicle stands
        goto = 'type = "goto"\nposition = [5.5, 0.0, -1.0]\nspeed = 0.5\n[[segment]]\n'
        text = HOVER.format(extra=extra).replace('type = "hover"', goto + 'type = "hover"')
        mission = parse_mission(text, "<test>")
        flight.core = FlightCore(FlightPlan.for_mission(mission, RATE, MODEL.hover_thrust),
                                 make_controller("cfo-mcpcc", MODEL, 1.0 / RATE))  # fmt: skip
    acts = flight.core.tick(0.0, pose(0.0, position, valid), RATE, flight.status)
    assert flight.core.phase == Phase.REFUSED and flight.core.finished
    assert said in flight.core.outcome.reason and not acts.commands and acts.setpoint is None


def test_arming_is_asked_again_while_denied_then_refused_with_the_vehicles_reason() -> None:
    flight = Flight()
    flight.refuse["arm"] = "COMMAND_DENIED"
    flight.tick(ARM_RETRY - 0.1)
    arms = flight.sent.count("arm")
    assert flight.core.phase == Phase.ARMING and arms == pytest.approx(ARM_RETRY / 0.5, abs=1)
    flight.tick(0.5)
    assert flight.core.phase == Phase.REFUSED
    assert flight.core.outcome.reason == "the vehicle refused to arm: COMMAND_DENIED"
    other = Flight()
    other.refuse["offboard"] = "COMMAND_DENIED"
    other.tick()
    assert other.core.outcome.reason == "the vehicle refused OFFBOARD: COMMAND_DENIED"
    assert other.sent[-1] == "release"  # no stream left behind for PX4 to take OFFBOARD on


@pytest.mark.parametrize("mode", ["HOLD", "LAND", "POSCTL", "RETURN_TO_LAUNCH"])
def test_a_mode_nobody_asked_for_hands_the_vehicle_over_and_nothing_is_sent_after(mode) -> None:
    flight = Flight()
    flight.airborne_mission()
    before = len(flight.sent)
    acts = flight.becomes(mode=mode)
    assert flight.core.phase == Phase.YIELDED and acts.release and acts.setpoint is None
    at = flight.now - flight.core.began
    assert flight.core.outcome.summary == f"YIELDED: {mode} by another source at t = {at:.1f} s"
    assert flight.events[-1].startswith("mission → yielded: YIELDED")
    flight.tick(20.0)  # the mission's end passes, the vehicle stays in the air
    assert flight.sent[before:] == ["release"] and not flight.core.finished
    flight.carry_out(flight.core.kill(flight.now))  # the operator's kill still works
    assert flight.sent[-2:] == ["release", "kill"]
    flight.becomes(armed=False)
    assert flight.core.finished and flight.core.outcome.kind == "yielded"


def test_a_disarm_nobody_asked_for_is_a_yield_and_quitting_after_one_sends_nothing() -> None:
    flight = Flight()
    flight.airborne_mission()
    flight.becomes(armed=False)
    assert flight.core.phase == Phase.YIELDED and flight.core.finished
    assert flight.core.outcome.reason.startswith("disarmed by another source")
    other = Flight()
    other.airborne_mission()
    other.becomes(mode="HOLD")
    before = len(other.sent)
    acts = other.carry_out(other.core.abort(other.now))
    assert other.core.finished and other.sent[before:] == [] and not acts.commands
    assert "operator quit" in other.events[-1]


def test_a_vehicle_that_disarms_itself_on_the_ground_ends_the_flight_not_a_yield() -> None:
    """PX4 disarms a vehicle 2 s on the ground (COM_DISARM_LAND): after the scored window
    that is the mission's own landing, completed; before its end the mission was not
    flown, a loss. Either way nothing more is sent."""
    end = Flight().core.plan.tracking_window[1]
    landed = Flight()
    landed.airborne_mission()
    landed.tick(end - 5.0 + 0.5)
    landed.becomes(in_air=False)
    landed.becomes(armed=False)
    assert landed.core.phase == Phase.LANDED and landed.core.finished
    assert landed.core.outcome.kind == "completed"
    hopped = Flight()
    hopped.airborne_mission()
    hopped.becomes(in_air=False)
    before = len(hopped.sent)
    hopped.becomes(armed=False)
    assert hopped.core.outcome.kind == "lost" and hopped.core.finished
    assert hopped.core.outcome.reason == "disarmed on the ground inside the mission"
    assert hopped.sent[before:] == ["release"]


def test_the_mode_asked_for_may_show_late_but_not_never() -> None:
    """OFFBOARD accepted while the heartbeat still says HOLD: tolerated for CONFIRM s after
    the acceptance; still HOLD after that, someone switched it back."""
    flight = Flight()
    flight.vehicle_does = lambda kind: None  # the heartbeat shows nothing new yet
    flight.status = VehicleStatus(True, "HOLD", False, 0.0)
    flight.tick(CONFIRM - 0.1)
    assert flight.core.phase == Phase.MISSION
    flight.tick(0.2)
    assert flight.core.phase == Phase.YIELDED
    assert "OFFBOARD was accepted, never shown" in flight.core.outcome.reason


def test_the_guard_holds_then_lands_and_a_hold_that_shows_after_the_land_is_no_yield() -> None:
    flight = Flight()
    flight.airborne_mission()
    flight.vehicle_does = lambda kind: None  # modes show only when the test says
    acts = flight.tick(position=(6.0, 0.0, -1.0))
    assert flight.core.phase == Phase.FAILSAFE and acts.row is not None and acts.row.tripped
    assert acts.setpoint is None and flight.sent[-2:] == ["release", "hold"]
    assert flight.events[-1].startswith("mission → failsafe: GUARD: geofence")
    flight.tick(1.9)
    assert flight.core.phase == Phase.FAILSAFE
    flight.tick(0.2)
    assert flight.core.phase == Phase.LANDING and flight.sent[-1] == "land"
    flight.becomes(mode="HOLD")  # the hold asked first shows now: explained
    flight.becomes(mode="LAND")
    assert flight.core.phase == Phase.LANDING
    flight.becomes(armed=False, in_air=False)
    assert flight.core.outcome.kind == "lost" and flight.core.outcome.reason.startswith("geofence")


def test_px4s_own_failsafe_during_the_guards_hold_ends_groundctls_landing() -> None:
    flight = Flight()
    flight.airborne_mission()
    flight.tick(position=(6.0, 0.0, -1.0))
    flight.becomes(mode="RETURN_TO_LAUNCH")  # PX4 decided to return on its own
    flight.tick(5.0)
    assert "land" not in flight.sent and flight.core.phase == Phase.YIELDED
    outcome = flight.core.outcome
    assert outcome.kind == "lost" and outcome.then.startswith("RETURN_TO_LAUNCH by another")
    assert (
        outcome.summary.startswith("LOST: geofence")
        and "; then RETURN_TO_LAUNCH" in outcome.summary
    )


def test_a_land_into_a_silent_link_is_asked_again_once_the_vehicle_is_heard() -> None:
    flight = Flight()
    flight.airborne_mission()
    flight.silent.add("land")
    flight.tick(flight.core.trajectory.duration)
    assert flight.core.phase == Phase.LANDING and flight.sent.count("land") == 1
    assert flight.sent.index("hold") < flight.sent.index("land")
    flight.silent.clear()
    flight.tick(LAND_RETRY + 0.1)  # the first is still unanswered: no second on top of it
    assert flight.sent.count("land") == 1
    flight.core.pending.clear()  # MAVSDK gave up on it (its answer: a timeout)
    flight.tick(LAND_RETRY + 0.1)
    assert flight.sent.count("land") == 2 and flight.status.mode == "LAND"


def test_the_operators_abort_holds_then_lands_and_the_kill_disarms_at_once() -> None:
    flight = Flight()
    flight.airborne_mission()
    flight.carry_out(flight.core.abort(flight.now))
    assert flight.core.phase == Phase.HOLD and flight.sent[-2:] == ["release", "hold"]
    assert "operator abort: hold, then land in 2 s" in flight.events[-1]
    flight.tick(2.1)
    assert flight.core.phase == Phase.LANDING
    flight.becomes(armed=False)
    assert flight.core.outcome.kind == "aborted"
    killed = Flight()
    killed.airborne_mission()
    killed.carry_out(killed.core.kill(killed.now))
    assert killed.sent[-2:] == ["release", "kill"] and killed.core.phase == Phase.LANDING
    killed.becomes(armed=False)
    assert killed.core.finished
    assert killed.core.outcome.summary == "KILLED: operator kill"


def test_a_mission_may_retake_control_from_the_modes_its_guard_names() -> None:
    flight = Flight('retake = ["HOLD"]')
    flight.airborne_mission()
    flight.becomes(mode="HOLD")
    assert flight.core.phase == Phase.MISSION and flight.sent[-1] == "offboard"
    assert "re-taking control" in flight.events[-1] and flight.status.mode == "OFFBOARD"
    flight.becomes(mode="LAND")  # never from Land (PX4's failsafes use it)
    assert flight.core.phase == Phase.YIELDED
    with pytest.raises(MissionError, match="retake: must be a list of modes"):
        parse_mission(HOVER.format(extra='retake = ["LAND"]'), "<test>")


def test_on_the_ground_inside_the_mission_is_a_crash_the_guard_catches() -> None:
    flight = Flight()
    flight.airborne_mission()
    flight.becomes(in_air=False)
    flight.tick(0.4)
    assert flight.core.phase == Phase.MISSION  # a moment's flag is not a crash
    flight.tick(0.2)
    assert flight.core.phase == Phase.FAILSAFE
    assert flight.core.outcome.reason == "on the ground inside the mission"
    never = Flight()  # a vehicle that never takes off is not flying the mission either
    never.tick()
    start = never.core.plan.tracking_window[0]
    never.tick(start - 0.1)
    assert never.core.phase == Phase.MISSION  # the takeoff: on the ground is no fault yet
    never.tick(0.7)
    assert never.core.outcome.reason == "on the ground inside the mission"


def test_the_schedule_and_the_excitation_go_out_at_their_mission_times() -> None:
    text = HOVER.format(extra="") + "[[disturbance]]\nat = 4.0\nwind = [1.0, 0.0, 0.0]\n"
    mission = parse_mission(text, "<test>")
    plan = FlightPlan.for_mission(mission, RATE, MODEL.hover_thrust,
                                  excitation=lambda t: (0.01, -0.02, 0.05))  # fmt: skip
    flight = Flight()
    flight.core = FlightCore(plan, make_controller("cfo-mcpcc", MODEL, 1.0 / RATE))
    flight.tick()
    flight.becomes(in_air=True)
    plain = make_controller("cfo-mcpcc", MODEL, 1.0 / RATE)
    acts = flight.tick(3.9)
    assert "params" not in flight.sent
    flight.tick(0.2)
    assert flight.sent.count("params") == 1 and "disturbance at 4 s" in " ".join(flight.events)
    assert acts.setpoint is not None and acts.row is not None
    assert acts.setpoint.roll == pytest.approx(acts.row.output.setpoint.roll + 0.01)
    assert acts.setpoint.pitch == pytest.approx(acts.row.output.setpoint.pitch - 0.02)
    assert plain is not flight.core.controller


def test_on_mocap_a_pose_is_stepped_on_once_by_its_measured_interval_bounded() -> None:
    period = 1.0 / RATE
    flight = Flight(on_mocap=True, step_bounds=(0.25 * period, 2.5 * period))
    flight.tick()
    core, status = flight.core, flight.status
    steps = []
    for received in (0.02, 0.03, 0.0302, 0.2):
        sample = pose(received)
        acts = core.tick(received, sample, RATE, status)
        assert acts.row is not None and acts.row.t == pytest.approx(received - core.began)
        steps.append(acts.row.step_dt)
        core.settle()
        again = core.tick(received + 0.01, sample, RATE, status)  # the same pose: the guard only
        assert again.setpoint is None and again.row is None
    assert steps[1:] == pytest.approx([0.01, 0.25 * period, 2.5 * period])


def test_a_setpoint_of_the_autopilots_own_controller_cannot_be_excited() -> None:
    from groundctl.control.types import PositionVelocitySetpoint

    setpoint = PositionVelocitySetpoint(np.zeros(3), np.zeros(3), 0.0)
    assert math.isnan(setpoint.attitude_thrust()[0])
    with pytest.raises(ConfigError, match="excitation needs attitude setpoints"):
        setpoint.perturbed(0.1, 0.0, 0.0)
