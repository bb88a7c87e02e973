"""Mission files: validation with file, line and field; continuous trajectories; the
shipped circle flown in the lockstep sim."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from groundctl.control.registry import CONTROLLERS, make_config, make_controller
from groundctl.flight.core import FlightPlan, Phase
from groundctl.mission.schema import MissionError, load_mission, parse_mission
from groundctl.mission.trajectory import MIN_JERK_PEAK, Move
from labspec.vehicle import PRESETS
from sim_bridge import lockstep
from sim_bridge.sim import Simulation, SimulationConfig

GOOD = """
[mission]
name = "t"
[controller]
name = "cfo-mcpcc"
[[segment]]
type = "takeoff"
altitude = 1.0
[[segment]]
type = "circle"
radius = 1.0
speed = 0.5
"""


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[mission\nname = 1", r"m\.toml: not valid TOML"),
        (
            GOOD.replace('name = "t"', 'name = "t"\ncolour = "red"'),
            r"m\.toml:4: mission\.colour: unknown field",
        ),
        (
            GOOD.replace('"cfo-mcpcc"', '"lqr"'),
            r"m\.toml:5: controller\.name: unknown controller 'lqr'",
        ),
        (
            GOOD.replace("speed = 0.5", "speed = 4.0"),
            r"m\.toml:12: segment\.speed: infeasible speed 4 m/s: needs 16\.0",
        ),
        (
            GOOD.replace("speed = 0.5", "speed = 9.0"),
            r"segment\.speed: infeasible speed 9 m/s \(at most 5\)",
        ),
        (
            GOOD.replace("altitude = 1.0", "altitude = -1.0"),
            r"m\.toml:8: segment\.altitude: must be > 0",
        ),
        (
            GOOD.replace('type = "circle"', 'type = "spiral"'),
            r"m\.toml:10: segment\.type: unknown segment type 'spiral'",
        ),
        (GOOD.replace("radius = 1.0", ""), r"segment\.type: circle needs 'radius'"),
        (GOOD + "[controller.gains]\nk_v = 6\nbogus = 1\n", r"controller\.gains: .*bogus"),
        ("[mission]\nname = 'x'\n", r"a mission needs at least one \[\[segment\]\]"),
    ],
)
def test_bad_missions_name_file_line_and_field(text, message):
    with pytest.raises(MissionError, match=message):
        parse_mission(text, "m.toml")


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "nope.toml")


def test_min_jerk_move_reaches_its_peak_speed_and_rests_at_the_ends():
    move = Move.at_speed(np.zeros(3), np.array([3.0, 4.0, 0.0]), 1.0)
    assert move.duration == pytest.approx(MIN_JERK_PEAK * 5.0)
    speeds = [np.linalg.norm(move.at(t).velocity) for t in np.linspace(0, move.duration, 501)]
    assert max(speeds) == pytest.approx(1.0, rel=1e-4)
    assert speeds[0] == speeds[-1] == 0.0


def test_shipped_circle_is_continuous_and_round():
    mission = load_mission("missions/circle.toml")
    trajectory = mission.trajectory()
    times = np.arange(0.0, trajectory.duration, 0.002)
    refs = [trajectory.at(t) for t in times]
    p = np.array([r.position for r in refs])
    v = np.array([r.velocity for r in refs])
    assert np.abs(np.diff(p, axis=0)).max() < 0.002  # no position jumps (≤ 1 m/s × 2 ms)
    assert np.abs(np.diff(v, axis=0)).max() < 0.01  # no velocity jumps
    np.testing.assert_allclose(np.gradient(p, times, axis=0)[5:-5], v[5:-5], atol=2e-3)
    circling = [r.position for t, r in zip(times, refs, strict=True) if 6.0 < t < 25.0]
    centre = np.array([-1.0, 0.0, -1.0])
    radii = np.linalg.norm(np.array(circling) - centre, axis=1)
    np.testing.assert_allclose(radii, 1.0, atol=1e-9)
    np.testing.assert_allclose(p[-1], [0.0, 0.0, 0.0], atol=1e-9)  # back on the ground


def test_shipped_circle_flies_in_the_lockstep_sim():
    mission = load_mission("missions/circle.toml")
    vehicle = PRESETS["standard"]
    model = vehicle.known_model()
    controller = make_controller(
        mission.controller, model, config=mission.config_for(mission.controller)
    )
    plan = FlightPlan.for_mission(mission, 100.0, model.hover_thrust)
    flight = lockstep.fly(Simulation(SimulationConfig(vehicle=vehicle)), controller, plan)
    log = flight.log
    error = np.linalg.norm(flight.truth - log.reference, axis=1)
    circling = (log.t_outer > 6.0) & (log.t_outer < 25.0)
    rmse = math.sqrt(float(np.mean(error[circling] ** 2)))
    assert rmse < mission.success["max_rmse_m"] / 5
    assert flight.outcome.kind == "completed"
    assert flight.phases[-2:] == (Phase.LANDING, Phase.LANDED)  # landed and disarmed, by PX4
    assert not log.landed[(log.t > 3.0) & (log.t < 30.0)].any()
    assert abs(log.position[-1, 2]) < 0.05


MISSIONS = Path(__file__).parents[2] / "missions"


@pytest.mark.parametrize(
    "path",
    sorted(p for p in MISSIONS.glob("**/*.toml") if not {"vehicles", "campaigns"} & set(p.parts)),
    ids=lambda p: p.name,
)
def test_every_shipped_mission_validates_and_has_a_finite_reference(path):
    mission = load_mission(path)
    trajectory = mission.trajectory()
    for t in np.linspace(0.0, trajectory.duration, 200):
        ref = trajectory.at(float(t))
        assert np.all(np.isfinite(ref.position)) and np.all(np.isfinite(ref.velocity))
    start, end = mission.tracking_window()
    assert 0.0 <= start < end <= trajectory.duration
    mission.check_reference()  # inside its own guard limits
    for name in CONTROLLERS:
        mission.config_for(name)  # every controller has a valid config for it
    assert all(0.0 <= d.at <= trajectory.duration for d in mission.disturbances)


def test_disturbances_become_the_simulators_parameters():
    mission = parse_mission(
        GOOD
        + "[[disturbance]]\nat = 5\nwind = [3, 0, 0]\nfan = 4.5\n"
        + "[[disturbance]]\nat = 2\npayload_mass = 0.5\npayload_length = 0.15\n"
        + "[[disturbance]]\nat = 9\nmotor = 2\nefficiency = 0.8\n"
    )
    assert [d.at for d in mission.disturbances] == [2.0, 5.0, 9.0]  # in time order
    first, second, third = mission.disturbances
    assert first.params == (("SIM_PLD_LEN", 0.15), ("SIM_PLD_MASS", 0.5))  # length first
    assert dict(second.params) == {
        "SIM_WIND_N": 3.0, "SIM_WIND_E": 0.0, "SIM_WIND_D": 0.0, "SIM_FAN_SPD": 4.5,
    }  # fmt: skip
    assert third.params == (("SIM_MOT2_EFF", 0.8),)
    assert "motor 2 at 80%" in third.summary


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("wind = [3, 0, 0]\n", "needs 'at'"),
        ("at = 1\n", "changes nothing"),
        ("at = 1\nmotor = 5\nefficiency = 0.5\n", "motor: must be in [1, 4]"),
        ("at = 1\nmotor = 2\n", "motor and efficiency go together"),
        ("at = 1\nwind = [30, 0, 0]\n", "out of range"),
        ("at = 1\ngust = 3\n", "unknown field"),
    ],
)
def test_bad_disturbances_are_refused(item, message):
    with pytest.raises(MissionError, match=re.escape(message)):
        parse_mission(GOOD + "[[disturbance]]\n" + item)


def test_gains_for_other_controllers_and_their_errors():
    mission = parse_mission(GOOD + "[gains.ladrc]\nwhy = 'slower'\nk_a1 = 0.5\n")
    assert mission.config_for("ladrc").k_a1 == 0.5
    assert mission.config_for("nlmpc") == make_config("nlmpc")  # published
    with pytest.raises(MissionError, match="unknown controller 'lqr'"):
        parse_mission(GOOD + "[gains.lqr]\nk = 1\n")
    with pytest.raises(MissionError, match="must be a string"):
        parse_mission(GOOD + "[gains.ladrc]\nwhy = 3\n")


def test_a_reference_outside_the_geofence_is_refused():
    mission = parse_mission(
        GOOD.replace("radius = 1.0", "radius = 3.0") + "[guard]\ngeofence_max = [2.0, 2.0, 0.5]\n"
    )
    with pytest.raises(MissionError, match="leaves the guard's limits"):
        mission.check_reference()
