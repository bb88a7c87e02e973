"""The observer is there to reject what the model gets wrong: a vehicle file off by a
factor in mass (hover thrust) still flies, over the PX4-faithful inner loop."""

import math
from pathlib import Path

import numpy as np
import pytest

from groundctl.bench.design_model import circle
from groundctl.control.registry import make_controller
from groundctl.mission.schema import load_mission
from groundctl.mission.vehicle_model import VehicleModel
from labspec.vehicle import PRESETS
from sim_bridge.inner.attitude import InnerLoopConfig
from sim_bridge.sim import MocapModel, Simulation, SimulationConfig

CIRCLE = load_mission(Path(__file__).parents[2] / "missions" / "circle.toml")
SIH = PRESETS["px4-sih"]


@pytest.mark.parametrize("mass_factor", [0.5, 1.0, 1.45])
def test_a_vehicle_file_wrong_in_mass_still_flies_the_circle(mass_factor):
    """The SIH airframe hovers at 0.490; the file says ``mass_factor`` × that (0.5: the
    model thinks it half as heavy; 1.45: heavier, as far as a 0.71 hover goes)."""
    believed = VehicleModel("wrong", SIH.hover_throttle * mass_factor).known_model()
    config = SimulationConfig(
        vehicle=SIH, inner=InnerLoopConfig(kind="px4"), airborne=True,
        initial_position=(1.0, 0.0, -1.0),
    )  # fmt: skip
    sim = Simulation(config)
    controller = make_controller("cfo-mcpcc", believed, 0.01, CIRCLE.config_for("cfo-mcpcc"))
    log = sim.fly(controller, circle, 30.0, rate_hz=100.0, measurement=MocapModel())
    tail = log.t_outer > 15.0
    error = log.position[np.searchsorted(log.t, log.t_outer[tail])] - log.reference[tail]
    rmse = math.sqrt(float(np.mean(np.sum(error**2, axis=1))))
    tilt = np.degrees(
        np.arccos(np.clip(1 - 2 * (log.attitude[:, 1] ** 2 + log.attitude[:, 2] ** 2), -1, 1))
    )
    assert not log.landed.any()
    assert tilt.max() < 25.0
    assert rmse < 0.05, f"{mass_factor}x: RMSE {rmse:.4f} m"
