"""Feasibility before arming: the reference against the vehicle's thrust, tilt, speed and
attitude loop, with the predicted tracking beside each limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from groundctl.control.types import G
from groundctl.mission.feasibility import check_feasibility, fast_motion, lag_frequency_hz
from groundctl.mission.schema import parse_mission
from groundctl.mission.trajectory import min_jerk
from groundctl.mission.vehicle_model import load_vehicle_model

ROOT = Path(__file__).resolve().parents[2]
PX4 = load_vehicle_model(ROOT / "missions" / "vehicles" / "px4-sih.toml")
HOVER = 0.5


def climb_file(folder: Path, duration: float) -> Path:
    """A 1 m rest-to-rest climb (from 1 m to 2 m up) in ``duration`` s, with its exact
    velocity and acceleration."""
    rows = ["t,north,east,down,v_north,v_east,v_down,a_north,a_east,a_down"]
    for t in np.linspace(0.0, duration, 201):
        s, ds, dds = min_jerk(t / duration)
        rows.append(f"{t},0,0,{-1 - s},0,0,{-ds / duration},0,0,{-dds / duration**2}")
    path = folder / f"climb-{duration:g}.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def mission_for(path: Path, extra: str = "") -> object:
    text = (
        "[[segment]]\ntype = 'takeoff'\naltitude = 1.0\n"
        f"[[segment]]\ntype = 'trajectory'\nfile = '{path.name}'\n"
        "[[segment]]\ntype = 'land'\n[guard]\nmax_altitude = 3.0\n" + extra
    )
    return parse_mission(text, str(path.parent / "m.toml"))


def test_the_thrust_limit_refuses_a_climb_too_hard_and_passes_one_inside_it(tmp_path):
    # min-jerk peak acceleration 5.77 d/T²: 0.8 s needs (g + 9.0) × 0.5 / g = 0.96 of T_max
    hard = check_feasibility(mission_for(climb_file(tmp_path, 0.8)), HOVER, None)
    easy = check_feasibility(mission_for(climb_file(tmp_path, 1.2)), HOVER, None)
    thrust = {limit.name: limit for limit in hard.limits}["thrust"]
    assert thrust.need == pytest.approx((G + 5.7735 / 0.64) * HOVER / G, rel=1e-3)
    assert [limit.name for limit in hard.refused] == ["thrust"]
    assert "thrust 0.96 of T_max at t = " in hard.refusal()
    assert not easy.refused
    assert "jerk" in easy.skipped  # no attitude loop: what is left out is said


def test_a_lower_thrust_limit_in_the_mission_refuses_the_easy_climb(tmp_path):
    strict = check_feasibility(mission_for(climb_file(tmp_path, 1.2), "max_thrust = 0.6\n"),
                               HOVER, None)  # fmt: skip
    assert [limit.name for limit in strict.refused] == ["thrust"]


def test_the_limits_on_the_identified_loop_come_with_the_predicted_error(tmp_path):
    found = check_feasibility(mission_for(climb_file(tmp_path, 1.2)), PX4.hover_thrust,
                              PX4.attitude_loop, ["cfo-mcpcc", "px4-position"])  # fmt: skip
    names = [limit.name for limit in found.limits]
    assert names == ["thrust", "tilt", "speed", "jerk", "spectrum"]
    assert list(found.predictions) == ["cfo-mcpcc"]  # PX4's own controller is not modelled
    lines = found.describe()
    assert any("predicted error there cfo-mcpcc" in line for line in lines)
    assert any(line.startswith("  predicted cfo-mcpcc: RMSE") for line in lines)


def test_the_45_degree_frequency_of_a_pure_delay():
    from groundctl.control.attitude_loop import AttitudeLoopModel

    loop = AttitudeLoopModel(order=1, delay=0.1)  # phase −360° f τ: 45° at 1.25 Hz
    assert lag_frequency_hz(loop) == pytest.approx(1.25, abs=0.01)


def test_fast_motion_is_the_rms_above_the_cut():
    t = np.arange(0.0, 20.0, 0.01)
    slow, fast = 0.2 * np.sin(2 * np.pi * 0.25 * t), 0.01 * np.sin(2 * np.pi * 2.0 * t)
    accel = -((2 * np.pi * 0.25) ** 2) * slow - (2 * np.pi * 2.0) ** 2 * fast
    rms, _ = fast_motion(t, np.column_stack([accel, 0 * t, 0 * t]), 1.0)
    assert rms == pytest.approx(0.01 / np.sqrt(2), rel=1e-3)
