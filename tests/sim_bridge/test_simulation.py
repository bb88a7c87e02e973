"""The lockstep runner: determinism, transport delay, events, faults, the true
disturbance it logs, and clear errors for bad input."""

import math

import numpy as np
import pytest

from groundctl.control.outer import OuterLoop
from groundctl.control.registry import make_config, make_controller
from groundctl.control.types import ConfigError, Reference
from groundctl.mission.schema import GuardLimits
from labspec.vehicle import PRESETS
from sim_bridge.disturbances.payloads import SlungPayload
from sim_bridge.disturbances.wind import ConstantWind, Dryden, FanJet
from sim_bridge.lockstep import fly_reference
from sim_bridge.sim import (
    MocapModel,
    MotorFault,
    ReleasePayload,
    RemoveWind,
    Setpoint,
    Simulation,
    SimulationConfig,
)

STANDARD = PRESETS["standard"]
STEADY_HOLD = {"k_v": [2.0, 2.0, 2.0], "observer_omega": [1.0, 1.0, 1.0]}
HOME = np.array([0.0, 0.0, -1.5])


def hold_position(config, duration, overrides=STEADY_HOLD):
    sim = Simulation(config)
    controller = make_controller(
        "cfo-mcpcc", config.vehicle.known_model(), config=make_config("cfo-mcpcc", overrides)
    )
    return fly_reference(sim, controller, lambda t: Reference(HOME.copy()), duration).mission_log


def gusty(seed):
    return SimulationConfig(
        airborne=True,
        initial_position=tuple(HOME),
        wind=(Dryden(w20=10.0), FanJet.aimed_at(tuple(HOME), 1.0, (1.0, 0.0, 0.0), 3.6)),
        payloads=(("load", SlungPayload(0.5, 0.15)),),
        seed=seed,
    )


def test_runs_are_deterministic_for_a_seed():
    a, b, c = (
        hold_position(gusty(1), 3.0),
        hold_position(gusty(1), 3.0),
        hold_position(gusty(2), 3.0),
    )
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.f_hat_velocity, b.f_hat_velocity)
    assert np.abs(a.wind - c.wind).max() > 0.05


def test_setpoints_arrive_after_the_transport_delay():
    sim = Simulation(
        SimulationConfig(airborne=True, initial_position=(0.0, 0.0, -20.0), transport_delay=0.03)
    )
    sim.hold(0.5, Setpoint.from_euler(0.0, 0.0, 0.0, STANDARD.hover_throttle))
    log = sim.hold(0.5, Setpoint.from_euler(0.2, 0.0, 0.0, STANDARD.hover_throttle))
    moving = log.t[np.abs(log.euler[:, 0]) > 1e-9]
    assert moving[0] == pytest.approx(0.53 + 0.002, abs=1e-9)  # one inner step to act


def test_motor_efficiency_loss_is_rejected_by_the_loops():
    config = SimulationConfig(
        airborne=True, initial_position=tuple(HOME), events=((2.0, MotorFault(1, 0.7)),)
    )
    log = hold_position(config, 8.0)
    error = np.linalg.norm(log.position - HOME, axis=1)
    assert error[log.t < 2.0].max() < 1e-6
    assert 0.005 < error.max() < 0.2
    assert error[log.t > 7.0].max() < 0.01
    # the loss shows up as a lumped roll/pitch disturbance that the inner CFO estimates
    late = log.t > 6.0
    assert np.abs(np.mean(log.f_hat_attitude[late, :2], axis=0)).max() > 1.0


def test_outer_f_hat_converges_to_the_logged_true_disturbance():
    config = SimulationConfig(
        airborne=True, initial_position=tuple(HOME), wind=(ConstantWind((4.0, -2.0, 0.0)),)
    )
    log = hold_position(config, 15.0)
    late = log.t_outer > 10.0
    truth = np.mean(log.f_true_velocity[late], axis=0)
    assert np.abs(truth[:2]).min() > 0.1  # the wind is a real disturbance
    np.testing.assert_allclose(np.mean(log.f_hat_velocity[late], axis=0), truth, atol=0.01)
    assert np.isnan(log.f_true_velocity[0]).all()


def test_the_realised_reading_leaves_the_attitude_loops_lag_out_of_f_true():
    """A 1 m step in x under steady wind, with a 0.1 s attitude loop (PX4's is 0.23 s):
    read with the commanded input, the lumped disturbance swings with the loop's lag; read
    with the input realised along the true attitude it is the wind's drag alone, which
    the two readings agree on once the vehicle is steady."""
    config = SimulationConfig(
        airborne=True, initial_position=tuple(HOME), wind=(ConstantWind((3.0, 0.0, 0.0)),),
        transport_delay=0.1,
    )  # fmt: skip
    sim = Simulation(config)
    controller = make_controller(
        "cfo-mcpcc", config.vehicle.known_model(), config=make_config("cfo-mcpcc", STEADY_HOLD)
    )
    target = HOME + np.array([1.0, 0.0, 0.0])
    step = lambda t: Reference((HOME if t < 5.0 else target).copy())
    log = fly_reference(sim, controller, step, 12.0).mission_log
    step = (log.t_outer > 5.0) & (log.t_outer < 7.0)
    commanded, realised = log.f_true_velocity[step, 0], log.f_true_velocity_realised[step, 0]
    assert np.std(commanded) > 3.0 * np.std(realised)
    steady = log.t_outer > 10.0
    np.testing.assert_allclose(
        np.mean(log.f_true_velocity[steady], axis=0),
        np.mean(log.f_true_velocity_realised[steady], axis=0),
        atol=0.02,
    )
    assert np.isnan(log.f_true_velocity_realised[0]).all()


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Setpoint.from_euler(0.0, 0.0, 0.0, math.nan), "thrust must be in"),
        (lambda: Setpoint(np.array([1.0, 1.0, 0.0, 0.0]), 0.5), "unit quaternion"),
        (lambda: Setpoint(np.array([math.nan, 0.0, 0.0, 0.0]), 0.5), "unit quaternion"),
        (lambda: Setpoint.from_euler(0.0, 0.0, 0.0, 1.5), "thrust must be in"),
        (lambda: MotorFault(5, 0.5), "motor must be 1..4"),
        (lambda: SimulationConfig(transport_delay=-0.1), "transport_delay"),
        (lambda: SimulationConfig(events=((math.inf, MotorFault(1, 0.5)),)), "event times"),
    ],
)
def test_bad_input_is_a_clear_error(make, message):
    with pytest.raises(ConfigError, match=message):
        make()


def test_events_on_absent_things_are_clear_errors():
    sim = Simulation(SimulationConfig(events=((0.1, RemoveWind("fan")),)))
    with pytest.raises(ConfigError, match="no active wind source 'fan'"):
        sim.advance(0.2)
    sim = Simulation(SimulationConfig(events=((0.1, ReleasePayload("box")),)))
    with pytest.raises(ConfigError, match="no payload 'box' attached"):
        sim.advance(0.2)


class _Recorder(OuterLoop):
    """Wraps a controller and keeps every state it is handed, with the sim time."""

    def __init__(self, inner, sim):
        self.inner, self.sim, self.seen = inner, sim, []

    def reset(self, state, reference):
        self.inner.reset(state, reference)

    def command(self, dt, state, reference):
        self.seen.append((self.sim.time, state.position.copy(), state.velocity.copy()))
        return self.inner.command(dt, state, reference)

    def settle(self):
        self.inner.settle()


def test_the_mocap_model_delivers_noisy_late_samples_at_its_rate():
    config = SimulationConfig(airborne=True, initial_position=tuple(HOME))
    sim = Simulation(config)
    controller = make_controller(
        "cfo-mcpcc", STANDARD.known_model(), config=make_config("cfo-mcpcc", STEADY_HOLD)
    )
    recorder = _Recorder(controller, sim)
    model = MocapModel(rate_hz=50.0, position_noise=0.002, latency=0.03, seed=3)
    slow = GuardLimits(mocap_rate_window=(30.0, 1000.0))  # the guard holds below 60 Hz
    hold = lambda t: Reference(HOME.copy())
    flight = fly_reference(sim, recorder, hold, 4.0, measurement=model, guard=slow)
    assert flight.outcome.kind == "completed"
    log = flight.mission_log
    times = np.array([t for t, _, _ in recorder.seen])
    seen = np.array([p for _, p, _ in recorder.seen])
    fresh = np.any(np.diff(seen, axis=0) != 0, axis=1)
    assert fresh.sum() / 4.0 == pytest.approx(50.0, abs=1.5)  # a new sample 50 times a second
    true_at = np.array([log.position[np.searchsorted(log.t, t)] for t in times])
    noise = (seen - true_at)[times > 1.0]
    # noise, plus what the vehicle moved in the 30–50 ms the sample is old
    assert np.all((noise.std(axis=0) > 0.0015) & (noise.std(axis=0) < 0.003))
    # the first sample is only seen once the latency has passed: it is the one from t = 0
    assert np.allclose(seen[: int(0.03 * 100)], seen[0])


def test_a_mocap_model_flight_is_deterministic_for_its_seed():
    def run():
        sim = Simulation(SimulationConfig(airborne=True, initial_position=tuple(HOME)))
        controller = make_controller(
            "cfo-mcpcc", STANDARD.known_model(), config=make_config("cfo-mcpcc", STEADY_HOLD)
        )
        hold = lambda t: Reference(HOME.copy())
        return fly_reference(sim, controller, hold, 2.0, measurement=MocapModel()).mission_log

    first, second = run(), run()
    assert np.array_equal(first.position, second.position)
    assert np.abs(first.position[-1] - HOME).max() < 0.01
