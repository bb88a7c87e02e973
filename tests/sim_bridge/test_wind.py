"""Wind sources: Dryden statistics, the fan jet and tunnel fields, gusts and schedules."""

import math

import numpy as np
import pytest

from groundctl.control.types import ConfigError
from sim_bridge.disturbances.wind import (
    ConstantWind,
    Dryden,
    FanJet,
    Gust,
    WindSchedule,
    WindTunnel,
    spatial_wind,
)
from sim_bridge.sim import RemoveWind, Setpoint, Simulation, SimulationConfig


def autocorrelation(x, max_lag):
    x = x - x.mean()
    n = len(x)
    spectrum = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:max_lag] / np.arange(n, n - max_lag, -1)
    return acf / acf[0]


def test_dryden_matches_its_spectrum_variance_and_correlation():
    dt, airspeed = 0.01, 10.0
    turbulence = Dryden(altitude=2.0, airspeed=airspeed, seed=3)
    samples = np.concatenate(
        [turbulence.sample(np.arange(k, k + 100000) * dt) for k in range(0, 2_000_000, 100000)]
    )
    sigma, length = turbulence.sigma, turbulence.length
    # MIL-F-8785C low altitude at 2 m (6.56 ft): L_w = h, L_u = h / (0.177 + 0.000823 h)^1.2.
    h_ft = 2.0 / 0.3048
    assert length[2] == pytest.approx(2.0)
    assert length[0] == pytest.approx(h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * 0.3048)
    np.testing.assert_allclose(samples.std(axis=0), sigma, rtol=0.04)
    for axis in range(3):
        scale = length[axis] / airspeed  # correlation time
        lag = round(scale / dt)
        rho = autocorrelation(samples[:, axis], 12 * lag)
        if axis == 0:  # ρ(τ) = exp(−Vτ/L), integral L/V
            expected_rho, expected_integral = math.exp(-1.0), scale
        else:  # ρ(τ) = (1 − Vτ/2L) exp(−Vτ/L), integral L/(2V)
            expected_rho, expected_integral = 0.5 * math.exp(-1.0), scale / 2
        assert rho[lag] == pytest.approx(expected_rho, abs=0.03)
        assert np.sum(rho) * dt == pytest.approx(expected_integral, rel=0.12)


def test_dryden_is_deterministic_for_a_seed():
    t = np.arange(1000) * 0.001
    a, b, c = Dryden(seed=1).sample(t), Dryden(seed=1).sample(t), Dryden(seed=2).sample(t)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.01


def test_fan_jet_has_the_requested_speed_on_its_axis_and_decays_off_it():
    vehicle = (0.0, 0.0, -0.9)  # the paper: fan 1 m away on x, centre 0.9 m high
    fan = FanJet.aimed_at(vehicle, 1.0, (1.0, 0.0, 0.0), 5.5)
    rows = fan.row()[None, :]
    no_tunnel = np.zeros((0, 10))

    def at(point):
        out = np.zeros(3)
        spatial_wind(np.asarray(point, dtype=np.float64), rows, no_tunnel, out)
        return out

    np.testing.assert_allclose(at(vehicle), [5.5, 0.0, 0.0], rtol=1e-12)
    assert at((-1.5, 0.0, -0.9)) == pytest.approx([0.0, 0.0, 0.0])  # behind the fan
    half = 0.5 * fan.diameter + fan.spread * 1.0  # half-width at 1 m
    assert at((0.0, half, -0.9))[0] == pytest.approx(5.5 / 2, rel=1e-9)
    far = at((3.0, 0.0, -0.9))[0]
    core = fan.decay * fan.diameter
    assert far == pytest.approx(fan.exit_speed * core / 4.0)  # self-similar 1/x decay


def test_wind_tunnel_blows_inside_its_section_only_and_levels_map_to_speed():
    tunnel = WindTunnel.at_level(4, lower=(-1.0, -1.0, -2.0), upper=(1.0, 1.0, 0.0))
    assert tunnel.speed == 6.0
    rows = tunnel.row()[None, :]
    out = np.zeros(3)
    spatial_wind(np.array([0.0, 0.0, -1.0]), np.zeros((0, 10)), rows, out)
    np.testing.assert_allclose(out, [6.0, 0.0, 0.0])
    out[:] = 0.0
    spatial_wind(np.array([2.0, 0.0, -1.0]), np.zeros((0, 10)), rows, out)
    np.testing.assert_allclose(out, 0.0)
    with pytest.raises(ConfigError, match=r"level must be 1\.\.5"):
        WindTunnel.at_level(6)


def test_gust_and_schedule_shapes():
    gust = Gust(start=1.0, duration=2.0, peak=(0.0, 4.0, 0.0))
    values = gust.sample(np.array([0.5, 1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_allclose(values[:, 1], [0.0, 0.0, 4.0, 0.0, 0.0], atol=1e-12)
    schedule = WindSchedule(((1.0, (1.0, 0.0, 0.0)), (2.0, (3.0, 0.0, 0.0))))
    np.testing.assert_allclose(schedule.sample(np.array([0.0, 1.0, 1.5, 2.5]))[:, 0], [0, 1, 1, 3])
    with pytest.raises(ConfigError, match="increasing start times"):
        WindSchedule(((2.0, (1.0, 0.0, 0.0)), (1.0, (0.0, 0.0, 0.0))))
    with pytest.raises(ConfigError, match="fan axis must be a non-zero"):
        FanJet((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 3.0)


def test_sources_add_at_the_vehicle_and_can_be_switched_off():
    fan = FanJet.aimed_at((0.0, 0.0, -1.0), 1.0, (0.0, 1.0, 0.0), 3.0)
    sim = Simulation(
        SimulationConfig(
            airborne=True,
            initial_position=(0.0, 0.0, -1.0),
            translation_locked=True,
            wind=(ConstantWind((2.0, 0.0, 0.0)), fan),
            events=((0.5, RemoveWind("fan")),),
        )
    )
    log = sim.hold(1.0, Setpoint.from_euler(0.0, 0.0, 0.0, 0.5))
    assert np.abs(log.wind[log.t < 0.5] - [2.0, 3.0, 0.0]).max() < 1e-12
    assert np.abs(log.wind[log.t >= 0.5] - [2.0, 0.0, 0.0]).max() < 1e-12
