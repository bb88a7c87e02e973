"""The stability check against loops whose margins are known in closed form."""

import math
from pathlib import Path

import numpy as np
import pytest

from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.filters import VelocityFilter
from groundctl.control.registry import make_config, make_controller
from groundctl.control.stability import (
    LoopResponse,
    MeasurementPath,
    Plant,
    check,
    loop_response,
    margins,
)
from groundctl.control.types import KnownModel

MODEL = KnownModel(mass=2.0, max_thrust=40.0)
EXACT = MeasurementPath(pose_rate_hz=1000.0, pose_latency=0.0, attitude_latency=0.0,
                        differentiated=False)  # fmt: skip


def integrator_with_delay(k, tau, freq):
    s = 2j * math.pi * freq
    return LoopResponse("horizontal", freq, k * np.exp(-tau * s) / s)


@pytest.mark.parametrize(("k", "tau"), [(2.0, 0.1), (5.0, 0.05), (1.0, 0.3)])
def test_margins_of_an_integrator_with_delay(k, tau):
    """L = k e^{-τs}/s: crossover at ω = k, PM = 90° − kτ, phase −180° at ω = π/(2τ)
    where |L| = 2kτ/π."""
    m = margins(integrator_with_delay(k, tau, np.geomspace(0.01, 20.0, 60)))
    assert m.stable
    assert m.crossover_hz == pytest.approx(k / (2 * math.pi), rel=1e-3)
    assert m.phase_margin_deg == pytest.approx(90.0 - math.degrees(k * tau), abs=0.05)
    assert m.gain_margin_hz == pytest.approx(1.0 / (4 * tau), rel=5e-3)  # between lines
    assert m.gain_margin_db == pytest.approx(-20 * math.log10(2 * k * tau / math.pi), abs=0.02)


def test_a_loop_past_its_gain_margin_is_unstable():
    """k τ > π/2: the Nyquist plot encircles −1 (a pair of right-half-plane poles)."""
    m = margins(integrator_with_delay(20.0, 0.1, np.geomspace(0.01, 20.0, 80)))
    assert not m.stable
    assert m.phase_margin_deg < 0


def test_a_crossover_near_the_lowest_line_is_judged_from_slope_and_phase():
    """L = k/(s(1 + s/a)) crossing at 0.09 Hz, probed from 0.06 Hz only: |L| there is a few
    dB, but slope and phase both say one integrator, so the verdict stands."""
    freq = np.geomspace(0.0586, 8.0, 40)
    s = 2j * math.pi * freq
    m = margins(LoopResponse("horizontal", freq, 0.56 / (s * (1 + s / 6.0))))
    assert 0.0 < 20 * math.log10(abs(0.56 / s[0])) < 20.0
    assert m.judged and m.stable
    assert m.crossover_hz == pytest.approx(0.089, rel=0.03)


@pytest.mark.parametrize(("gain", "phase_rad"), [(2.0, 0.5), (0.5, -0.5), (2.5, 0.6)])
def test_a_lowest_line_a_few_db_off_does_not_change_the_verdict(gain, phase_rad):
    """L = 16 (1 + s)³/(s⁴ (1 + s/60)²), CFO2's four integrators with the controller's
    zeros: closed-loop stable (all roots of s⁴(1 + s/60)² + 16(1 + s)³ in the left
    half-plane). The weakest probe line (f⁴ below 0.5 Hz) measured 6–8 dB and 30° off
    makes its two-line slope read 2 or 9 integrators; the verdict and margins stand."""
    characteristic = np.polyadd(
        np.polymul([1, 0, 0, 0, 0], np.polymul([1 / 60, 1], [1 / 60, 1])),
        16.0 * np.polymul(np.polymul([1, 1], [1, 1]), [1, 1]),
    )
    assert np.all(np.roots(characteristic).real < 0)
    freq = np.geomspace(0.0586, 8.0, 40)
    s = 2j * math.pi * freq
    exact = 16.0 * (1 + s) ** 3 / (s**4 * (1 + s / 60.0) ** 2)
    off = exact.copy()
    off[0] *= gain * np.exp(1j * phase_rad)
    clean, measured = (
        margins(LoopResponse("vertical", freq, exact)),
        margins(LoopResponse("vertical", freq, off)),
    )
    assert clean.stable and measured.stable and measured.judged
    assert measured.phase_margin_deg == pytest.approx(clean.phase_margin_deg, abs=0.1)
    assert measured.gain_margin_db == pytest.approx(clean.gain_margin_db, abs=0.1)


def test_a_band_that_misses_the_low_frequency_asymptote_cannot_be_judged():
    """Loop gain below 1 at the lowest line, or the slope of one integrator with the phase
    of two (an all-pass at the band's edge): no verdict, and no flight."""
    freq = np.geomspace(0.0586, 8.0, 40)
    s = 2j * math.pi * freq
    below = margins(LoopResponse("horizontal", freq, 0.2 / s))
    assert not below.judged and not below.stable
    assert "CANNOT JUDGE" in below.describe()
    # k (z − s)/(s (z + s)): |L| = k/ω, phase −90° − 2 atan(ω/z), about −190° at 0.06 Hz.
    twisted = margins(LoopResponse("horizontal", freq, 1.5 * (0.3 - s) / (s * (0.3 + s))))
    assert not twisted.judged and not twisted.stable


def test_the_probe_measures_the_controller_as_implemented():
    """CFO-MCPCC, realised input, exact model: the observer sees no disturbance and stays
    out of the loop, so L = A (k_v (s + k_p) + k_p D(s))/s², D the HOD2 derivative
    s(h1 s + h2)/(s² + h1 s + h2). Measured at 1 kHz through an exact path."""
    loop = AttitudeLoopModel(order=2, delay=0.02, natural_frequency=8.0, damping=0.6)
    config = make_config("cfo-mcpcc", {"k_p": [0.8, 0.8, 2.0], "k_v": [2.5, 2.5, 3.0]})
    dt = 1e-3
    measured = loop_response(make_controller("cfo-mcpcc", MODEL, dt, config), MODEL, loop, dt,
                             "horizontal", EXACT, None, record=25.6, settle=10.0)  # fmt: skip
    f = measured.frequency_hz
    s = 2j * math.pi * f
    k_p, k_v, c = 0.8, 2.5, config.hod_c[0]
    h1, h2 = 4 * c, 3 * c * c
    derivative = s * (h1 * s + h2) / (s * s + h1 * s + h2)
    expected = loop.tilt_response(2 * math.pi * f) * (k_v * (s + k_p) + k_p * derivative) / s**2
    band = f < 3.0  # forward Euler at 1 ms: within a percent and a degree below 3 Hz
    np.testing.assert_allclose(np.abs(measured.response[band]), np.abs(expected[band]), rtol=0.02)
    phase_error = np.degrees(np.angle(measured.response[band] / expected[band]))
    assert np.max(np.abs(phase_error)) < 1.5


def test_a_pure_velocity_loop_has_the_analytic_margins():
    """With k_p → 0 the MCPCC velocity loop on a delay-only attitude loop is
    L = k_v e^{-τs}/s (times the 1 ms hold): the margins of the first test."""
    k_v, tau = 3.0, 0.08
    loop = AttitudeLoopModel(order=1, delay=tau)
    config = make_config("cfo-mcpcc", {"k_p": [1e-6, 1e-6, 1.0], "k_v": [k_v, k_v, 3.0]})
    report = check("cfo-mcpcc", config, Plant(MODEL, loop, 1000.0, EXACT, None), ["horizontal"])
    (m,) = report.axes
    hold = math.degrees(k_v * 1e-3 / 2)
    assert m.phase_margin_deg == pytest.approx(90 - math.degrees(k_v * tau) - hold, abs=0.5)
    assert m.gain_margin_db == pytest.approx(-20 * math.log10(2 * k_v * tau / math.pi), abs=0.3)


@pytest.mark.parametrize("pose_rate", [97.0, 100.0, 101.0, 120.0])
def test_a_pose_stream_costs_its_latency_and_half_a_period(pose_rate):
    """The pure velocity loop again, at 100 Hz, its pose (and velocity) from a stream
    on its own clock 10 ms late: on average a pose is 10 ms + a zero-order hold of the
    stream old, PM = 90° − k_v (τ + 10 ms + T/2 + dt/2), whatever the two rates beat at.
    (CFO2 slowed to ω 0.01, out of the loop: it would see the pose's lag behind the
    vehicle's attitude as disturbance, a real but not a closed-form effect.)"""
    k_v, tau, latency, dt = 3.0, 0.08, 0.01, 0.01
    loop = AttitudeLoopModel(order=1, delay=tau)
    gains = {"k_p": [1e-6, 1e-6, 1.0], "k_v": [k_v, k_v, 3.0], "observer_omega": [0.01] * 3}
    config = make_config("cfo-mcpcc", gains)
    path = MeasurementPath(pose_rate, latency, attitude_latency=0.0, differentiated=False)
    (m,) = check("cfo-mcpcc", config, Plant(MODEL, loop, 1 / dt, path, None), ["horizontal"]).axes
    age = tau + latency + 0.5 / pose_rate + dt / 2
    assert m.phase_margin_deg == pytest.approx(90 - math.degrees(k_v * age), abs=0.2)


def test_the_verdict_does_not_hang_on_a_pose_rate_near_the_loop_rate():
    """LADRC on PX4 SITL's identified loop, flying PX4's 100 Hz position estimate at
    100 Hz: a measured stream rate of 101 Hz (a burst of arrivals) used to beat with the
    loop at 1 Hz and the check called the vertical loop UNSTABLE before arming."""
    from groundctl.mission.schema import load_mission
    from groundctl.mission.vehicle_model import load_vehicle_model

    root = Path(__file__).resolve().parents[2] / "missions"
    vehicle = load_vehicle_model(root / "vehicles" / "px4-sih.toml")
    config = load_mission(root / "circle-telemetry.toml").config_for("ladrc")
    found = []
    for pose_rate in (98.25, 99.75, 100.0, 101.0):
        path = MeasurementPath(pose_rate, 0.01, differentiated=False)
        plant = Plant(vehicle.known_model(), vehicle.attitude_loop, 100.0, path, None)
        (m,) = check("ladrc", config, plant, ["vertical"]).axes
        assert m.stable, pose_rate
        found.append((m.phase_margin_deg, m.gain_margin_db))
    margins_deg, margins_db = np.array(found).T
    assert np.ptp(margins_deg) < 1.0 and np.ptp(margins_db) < 0.5


def test_commanded_input_loses_the_margin_the_realised_input_keeps():
    """On a PX4-like attitude loop (T 0.25 s, 30 ms delay) the paper's literal observer
    input puts k_v + 4ω of velocity gain in the loop; the realised one does not."""
    loop = AttitudeLoopModel(order=1, delay=0.03, time_constant=0.25, thrust_time_constant=0.05)
    path = MeasurementPath()
    results = {}
    for kind in ("commanded", "realised"):
        gains = {"k_v": [2, 2, 2], "observer_omega": [1, 1, 1], "observer_input": kind}
        config = make_config("cfo-mcpcc", gains)
        plant = Plant(MODEL, loop, 100.0, path, lambda: VelocityFilter(20.0))
        report = check("cfo-mcpcc", config, plant, ["horizontal"])
        results[kind] = report.axes[0]
    assert not results["commanded"].stable
    assert results["realised"].stable and results["realised"].phase_margin_deg > 35


def test_the_vertical_probe_measures_the_observer_in_the_loop():
    """Along z the realised input is the commanded thrust, so CFO2 stays in the loop:
    w(1 − H) = −[k_v (k_p + s) + k_p D(s) + H s²] p with H = l(s + λ)/(s² + l s + λ l)
    the map from v̇ − b u to f̂, and s² p = T(s) w: L = T [k_v (k_p + s) + k_p D + H s²]
    / (s² (1 − H)), T the thrust loop."""
    loop = AttitudeLoopModel(thrust_time_constant=0.04, thrust_delay=0.01)
    k_p, k_v, omega = 2.0, 2.5, 1.2
    config = make_config("cfo-mcpcc", {"k_p": [0.5, 0.5, k_p], "k_v": [2.0, 2.0, k_v],
                                       "observer_omega": [1.0, 1.0, omega]})  # fmt: skip
    dt = 1e-3
    measured = loop_response(make_controller("cfo-mcpcc", MODEL, dt, config), MODEL, loop, dt,
                             "vertical", EXACT, None, record=25.6, settle=10.0)  # fmt: skip
    f = measured.frequency_hz
    s = 2j * math.pi * f
    c = config.hod_c[2]
    h1, h2 = 4 * c, 3 * c * c
    derivative = s * (h1 * s + h2) / (s * s + h1 * s + h2)
    gain, lam = 4 * omega, 3 * omega / 4
    h = gain * (s + lam) / (s * s + gain * s + lam * gain)
    thrust = loop.thrust_response(2 * math.pi * f)
    expected = thrust * (k_v * (k_p + s) + k_p * derivative + h * s * s) / (s * s * (1 - h))
    band = f < 3.0
    np.testing.assert_allclose(np.abs(measured.response[band]), np.abs(expected[band]), rtol=0.02)
    phase_error = np.degrees(np.angle(measured.response[band] / expected[band]))
    assert np.max(np.abs(phase_error)) < 1.5
