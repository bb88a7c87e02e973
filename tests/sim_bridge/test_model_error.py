"""The observer is there to reject what the model gets wrong: a vehicle file off by a
factor in mass (hover thrust) still flies, over the PX4-faithful inner loop."""

import math
from pathlib import Path

import numpy as np
import pytest

from groundctl.bench.design_model import circle
from groundctl.control.registry import make_controller
from groundctl.control.types import ConfigError, G
from groundctl.mission.schema import load_mission
from groundctl.mission.vehicle_model import VehicleModel
from labspec.vehicle import PRESETS
from sim_bridge.inner.attitude import InnerLoopConfig
from sim_bridge.lockstep import MocapSampler, fly_reference
from sim_bridge.sim import MocapModel, Simulation, SimulationConfig, hover_setpoint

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
    log = fly_reference(sim, controller, circle, 30.0, measurement=MocapModel()).mission_log
    tail = log.t_outer > 15.0
    error = log.position[np.searchsorted(log.t, log.t_outer[tail])] - log.reference[tail]
    rmse = math.sqrt(float(np.mean(np.sum(error**2, axis=1))))
    tilt = np.degrees(
        np.arccos(np.clip(1 - 2 * (log.attitude[:, 1] ** 2 + log.attitude[:, 2] ** 2), -1, 1))
    )
    assert not log.landed.any()
    assert tilt.max() < 25.0
    assert rmse < 0.05, f"{mass_factor}x: RMSE {rmse:.4f} m"


def test_with_errors_builds_the_vehicle_off_its_description_by_the_stated_fractions():
    base = PRESETS["standard"]
    flown = base.with_errors(mass=0.2, inertia=-0.1, thrust=0.05, motor_tau=0.5)
    assert flown.mass == pytest.approx(base.mass * 1.2)
    assert flown.inertia == pytest.approx(tuple(i * 0.9 for i in base.inertia))
    assert flown.max_thrust == pytest.approx(base.max_thrust * 1.05)
    assert flown.motor_time_constant_up == pytest.approx(base.motor_time_constant_up * 1.5)
    assert flown.motor_time_constant_down == pytest.approx(base.motor_time_constant_down * 1.5)
    assert (flown.arm_length, flown.moment_coefficient) == (base.arm_length,
                                                            base.moment_coefficient)  # fmt: skip
    with pytest.raises(ConfigError, match="mass error must be a fraction"):
        base.with_errors(mass=math.nan)


def test_the_inner_loop_and_known_model_keep_the_description_of_a_vehicle_built_heavier():
    """Hover thrust for the described vehicle on one 20 % heavier: it sinks at
    g (1 − 1/1.2), and the lumped disturbance the sim reports is against the description."""
    base = PRESETS["standard"]
    heavy = base.with_errors(mass=0.2)
    sim = Simulation(SimulationConfig(vehicle=heavy, design_vehicle=base, airborne=True,
                                      initial_position=(0.0, 0.0, -5.0)))  # fmt: skip
    assert sim.model == base.known_model()
    sim.send(hover_setpoint(base))
    sim.advance(0.5)
    start = sim.state().velocity[2]
    sim.advance(0.5)
    sink = (sim.state().velocity[2] - start) / 0.5
    assert sink == pytest.approx(G * (1 - 1 / 1.2), rel=0.1)
    same = Simulation(SimulationConfig(vehicle=base, airborne=True,
                                       initial_position=(0.0, 0.0, -5.0)))  # fmt: skip
    same.send(hover_setpoint(base))
    same.advance(1.0)
    assert abs(same.state().velocity[2]) < 0.05


def test_mocap_dropout_loses_that_share_of_frames_and_never_the_first():
    sim = Simulation(SimulationConfig(airborne=True, initial_position=(0.0, 0.0, -1.0)))
    counts = {}
    for dropout in (0.0, 0.3):
        sampler = MocapSampler(MocapModel(dropout=dropout, seed=3), sim)
        taken = 0
        for _ in range(1200):  # 10 s of 120 Hz frames
            sim.advance(sim.dt_inner)
            sampler.next_sample = sim.time
            before = len(sampler.pending)
            sampler.observe(sim)
            taken += len(sampler.pending) - before
            sampler.pending.clear()
        counts[dropout] = taken
    assert counts[0.0] == 1200
    assert counts[0.3] == pytest.approx(1200 * 0.7, abs=4 * math.sqrt(1200 * 0.3 * 0.7))
    with pytest.raises(ConfigError, match="dropout"):
        MocapModel(dropout=1.0)
