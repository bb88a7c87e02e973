"""The inner loop's measurement (sim_bridge.inner.sensors): the lag line returns the
state of exactly `lag` ago, the noise has its stated spread, the loop flies on what it
measures while f_true stays the truth's."""

import math
from dataclasses import replace

import numpy as np
import pytest

from groundctl.bench.scenarios import SCENARIO_DIR, load_scenario
from groundctl.control.rotations import quat_from_euler, quat_multiply
from groundctl.control.types import ConfigError
from groundctl.mission.schema import MissionError
from sim_bridge.dynamics import quadrotor as body
from sim_bridge.inner import attitude as inner
from sim_bridge.inner.sensors import SENSED_SIZE, SIH_GYRO_NOISE, InnerSensors, SensorSampler, sense
from sim_bridge.sim import Setpoint, Simulation, SimulationConfig


def state(k):
    x = np.zeros(body.STATE_SIZE)
    x[body.QUAT : body.QUAT + 4] = quat_from_euler(0.01 * k, -0.02 * k, 0.03 * k)
    x[body.RATE : body.RATE + 3] = (k, 2.0 * k, -k)
    return x


@pytest.mark.parametrize("lag_steps", [0, 1, 3])
def test_the_lag_line_returns_the_state_of_lag_steps_ago(lag_steps):
    sampler = SensorSampler(InnerSensors(lag=lag_steps / 500.0), 500.0, seed=0)
    assert sampler.history.shape == (lag_steps + 1, SENSED_SIZE)
    out = np.empty(SENSED_SIZE)
    for k in range(10):
        sense(state(k), sampler.history, sampler.head, np.zeros(6), out)
        past = state(max(k - lag_steps, 0))  # until the line fills, its oldest: the first
        np.testing.assert_allclose(out[:4], past[body.QUAT : body.QUAT + 4], atol=1e-15)
        np.testing.assert_allclose(out[4:], past[body.RATE : body.RATE + 3], atol=1e-15)


def test_noise_turns_the_attitude_in_the_body_frame_and_offsets_the_rates():
    history, head, out = np.zeros((1, SENSED_SIZE)), np.zeros(2), np.empty(SENSED_SIZE)
    x = state(2)
    noise = np.array([0.1, -0.2, 0.3, 0.004, 0.0, -0.003])
    sense(x, history, head, noise, out)
    np.testing.assert_allclose(out[4:], x[body.RATE : body.RATE + 3] + noise[:3], atol=1e-15)
    # the relative rotation q⁻¹ q_sensed is the small body rotation, angle |δ|
    q = x[body.QUAT : body.QUAT + 4]
    rel = quat_multiply(q * np.array([1, -1, -1, -1]), out[:4])
    assert 2 * math.atan2(np.linalg.norm(rel[1:]), rel[0]) == pytest.approx(0.005, rel=1e-3)
    np.testing.assert_allclose(rel[1:] / np.linalg.norm(rel[1:]), [0.8, 0.0, -0.6], atol=1e-6)


def test_the_noise_has_the_stated_spread_and_none_when_off():
    sensors = InnerSensors(gyro_noise=SIH_GYRO_NOISE, attitude_noise_deg=0.02)
    draws = SensorSampler(sensors, 500.0, seed=4).noise(40_000)
    expected = [*SIH_GYRO_NOISE, *[math.radians(0.02)] * 3]
    np.testing.assert_allclose(draws.std(axis=0), expected, rtol=0.03)
    np.testing.assert_allclose(draws.mean(axis=0), 0.0, atol=0.03 * max(expected))
    assert not np.any(SensorSampler(InnerSensors(), 500.0, seed=4).noise(100))


def hover_on_stand(sensors):
    config = SimulationConfig(
        airborne=True, initial_position=(0.0, 0.0, -1.0), translation_locked=True,
        inner_sensors=sensors, seed=1,
    )  # fmt: skip
    sim = Simulation(config)
    level = Setpoint.from_euler(0.02, 0.0, 0.0, sim.vehicle.hover_throttle)
    return sim, sim.hold(2.0, level)


def test_the_loop_flies_on_the_attitude_of_lag_ago():
    lag_steps = 4
    _, log = hover_on_stand(InnerSensors(lag=lag_steps / 500.0))
    seen, truth = log.euler[lag_steps:, :2], log.true_euler[:-lag_steps, :2]
    np.testing.assert_allclose(seen, truth, atol=1e-12)
    assert np.max(np.abs(log.euler[lag_steps:, 0] - log.true_euler[lag_steps:, 0])) > 1e-4


def test_f_true_is_the_truths_while_the_loop_reads_noisy_gyros():
    """eq. (7)'s lumped disturbance recomputed from the logged true attitude and rates
    and the applied torques: it matches row for row. Had it been taken from the noisy
    rates the loop reads, it would be off by about σ√2/dt ≈ 100 rad/s² in roll."""
    sim, log = hover_on_stand(InnerSensors(gyro_noise=SIH_GYRO_NOISE, attitude_noise_deg=0.02))
    dt = sim.dt_inner
    rates = np.array(
        [inner.euler_rates(q, *w)[1] for q, w in zip(log.attitude, log.rates, strict=True)]
    )
    b = 1.0 / np.asarray(sim.vehicle.inertia)
    recomputed = (rates[1:] - rates[:-1]) / dt - b * log.torque[:-1]
    np.testing.assert_allclose(log.f_true_attitude[1:], recomputed, rtol=1e-7, atol=1e-7)
    assert np.std(log.f_true_attitude[100:, 0]) < 20.0
    # and the loop did read noise: its Euler rates are not the truth's
    assert np.max(np.abs(log.euler[:, 0] - log.true_euler[:, 0])) > 1e-5


@pytest.mark.parametrize(
    "field, value",
    [("gyro_noise", (0.1, -0.1, 0.0)), ("gyro_noise", (0.1, 0.1)), ("gyro_noise", (math.nan,) * 3),
     ("attitude_noise_deg", -1.0), ("attitude_noise_deg", math.inf), ("lag", 0.5), ("lag", -0.001)],
)  # fmt: skip
def test_out_of_range_sensor_settings_are_refused(field, value):
    with pytest.raises(ConfigError, match=field):
        replace(InnerSensors(), **{field: value})


@pytest.mark.parametrize(
    "line, bad, field",
    [("gyro_noise = [0.14, 0.07, 0.03]", "gyro_noise = [0.14, -0.07, 0.03]", "gyro_noise"),
     ("attitude_noise_deg = 0.02", "attitude_noise_deg = 20.0", "attitude_noise_deg"),
     ("estimator_lag = 0.004", "estimator_lag = 0.5", "estimator_lag")],
)  # fmt: skip
def test_a_scenario_with_a_bad_sensor_setting_names_the_field(tmp_path, line, bad, field):
    text = (SCENARIO_DIR / "payload-roll.toml").read_text(encoding="utf-8")
    assert line in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(line, bad), encoding="utf-8")
    with pytest.raises(MissionError, match=rf"scenario\.{field}"):
        load_scenario(path)
