"""Vehicle files: what groundctl knows of a vehicle, as groundctl identify writes it."""

import math
from pathlib import Path

import numpy as np
import pytest

from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.types import G
from groundctl.mission.schema import MissionError, parse_mission
from groundctl.mission.vehicle_model import (
    VehicleModel,
    load_vehicle_model,
    vehicle_model_toml,
)

SHIPPED = sorted((Path(__file__).parents[2] / "missions" / "vehicles").glob("*.toml"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_vehicle_file_loads_with_an_attitude_loop(path):
    model = load_vehicle_model(path)
    assert model.attitude_loop is not None
    assert 0.1 < model.hover_thrust < 0.9


def test_the_outer_loop_needs_the_hover_thrust_not_the_mass():
    """b_z u_z = −U/m with U = thrust·T_max: only T_max/m = g/h enters the outer loop."""
    known = VehicleModel("v", 0.49).known_model()
    assert known.hover_thrust == pytest.approx(0.49)
    assert known.max_thrust / known.mass == pytest.approx(G / 0.49)
    np.testing.assert_allclose(known.input_gain[:2], [-G, -G])


def test_a_written_vehicle_file_reads_back(tmp_path):
    loop = AttitudeLoopModel(order=2, delay=0.043, natural_frequency=8.6, damping=0.74, gain=0.88,
                             thrust_time_constant=0.044, thrust_delay=0.002, drag=1.05)  # fmt: skip
    written = VehicleModel("px4-sih", 0.4906, loop)
    path = tmp_path / "v.toml"
    path.write_text(vehicle_model_toml(written, {"flight": "logs/x", "roll_gain": [0.9, 0.8]}))
    read = load_vehicle_model(path)
    assert read.hover_thrust == pytest.approx(0.4906, rel=1e-5)
    for name in ("order", "delay", "natural_frequency", "damping", "gain", "drag"):
        assert getattr(read.attitude_loop, name) == pytest.approx(getattr(loop, name), rel=1e-5)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[model]\n", "needs hover_thrust"),
        ("[model]\nhover_thrust = 1.5\n", "hover thrust must be in"),
        ("[model]\nhover_thrust = 0.5\n[attitude_loop]\norder = 3\n", "order must be 1 or 2"),
        ("[model]\nhover_thrust = 0.5\n[attitude_loop]\nlag = 0.2\n", "unknown field"),
        ("[model]\nhover_thrust = 0.5\n[loop]\n", "unknown table"),
        ("[model\n", "not valid TOML"),
    ],
)
def test_a_broken_vehicle_file_says_where(tmp_path, text, message):
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(MissionError, match=message) as err:
        load_vehicle_model(path)
    assert str(path) in str(err.value)


def test_a_mission_names_its_vehicle_file_relative_to_itself(tmp_path):
    text = (
        '[vehicle]\npreset = "standard"\nmodel = "vehicles/lab.toml"\n'
        '[[segment]]\ntype = "hover"\nduration = 1.0\n'
    )
    mission = parse_mission(text, str(tmp_path / "m.toml"))
    assert mission.vehicle_model == str(tmp_path / "vehicles" / "lab.toml")
    assert math.isfinite(mission.trajectory().duration)
