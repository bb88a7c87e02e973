"""groundctl identify's algorithms against loops whose responses are known."""

import math

import numpy as np
import pytest

from groundctl.control import identification as ident
from groundctl.control.attitude_loop import AttitudeLoopModel, simulate
from groundctl.control.types import ConfigError
from groundctl.runtime.identify import analyse

LOOP = AttitudeLoopModel(order=2, delay=0.025, natural_frequency=6.5, damping=0.55, gain=0.97,
                         thrust_time_constant=0.05, thrust_delay=0.008, drag=0.8)  # fmt: skip
HOVER = 0.49


def test_the_three_inputs_excite_disjoint_lines_within_their_peaks():
    e = ident.design_excitation(9.0, math.radians(4.0), 0.04)
    bins = [
        set(np.round(m.frequency_hz * e.period).astype(int)) for m in (e.roll, e.pitch, e.thrust)
    ]
    assert not (bins[0] & bins[1] or bins[0] & bins[2] or bins[1] & bins[2])
    t = np.arange(0.0, 60.0, 0.005)
    values = np.array([e(x) for x in t])
    assert np.max(np.abs(values[:, :2])) <= math.radians(4.0) * 1.01  # peak found by sampling
    assert np.max(np.abs(values[:, 2])) <= 0.04 * 1.01
    outside = (t < e.start) | (t > e.end)
    assert np.all(values[outside] == 0.0)
    assert np.max(np.abs(np.diff(values[:, 0]))) < math.radians(0.2)  # eased in, no step
    assert e.window[1] - e.window[0] == pytest.approx(e.period)


def test_a_bad_excitation_is_refused():
    with pytest.raises(ConfigError, match="tilt"):
        ident.design_excitation(9.0, math.radians(30.0))
    with pytest.raises(ConfigError, match="two periods"):
        ident.design_excitation(9.0, periods=1)


def translate(fine, accel_of, drag, window):
    """v̇ = accel − d v, integrated finely, started so that it does not drift over
    ``window`` (as a held position would not); returns the position."""
    v = np.zeros_like(fine)
    for k in range(1, len(fine)):
        v[k] = v[k - 1] + (accel_of[k - 1] - drag * v[k - 1]) * (fine[k] - fine[k - 1])
    inside = (fine >= window[0]) & (fine < window[1])
    v -= np.mean(v[inside])
    return np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(fine))])


def synthetic_flight(loop, hover, dt=0.01):
    """The ticks of an identification hover on a vehicle whose attitude loop is ``loop``:
    setpoints at 100 Hz (held), the vehicle's attitude at each tick, z from the thrust,
    x and y from the tilt through the loop's drag."""
    e = ident.design_excitation(9.0)
    t = np.arange(0.0, e.end + 3.0, dt)
    ex = np.array([e(x) for x in t])
    sp_thrust = hover + ex[:, 2]
    roll = simulate(loop, t, ex[:, 0])
    pitch = simulate(loop, t, ex[:, 1])
    fine = np.arange(0.0, t[-1], 0.001)  # thrust → a_z → z, integrated finely
    held = sp_thrust[np.minimum((fine / dt + 1e-9).astype(int), len(t) - 1)]
    realised = simulate(loop, fine, held - hover, tilt=False)
    z = -1.0 + translate(fine, -(9.80665 / hover) * realised, 0.0, e.window)
    g = 9.80665
    x = translate(fine, -g * np.interp(fine, t, pitch), loop.drag, e.window)
    y = translate(fine, g * np.interp(fine, t, roll), loop.drag, e.window)
    ticks = {
        "t": t, "sp_roll": ex[:, 0], "sp_pitch": ex[:, 1], "sp_thrust": sp_thrust,
        "vehicle_roll": roll, "vehicle_pitch": pitch, "roll": roll, "pitch": pitch,
        "z": np.interp(t, fine, z), "x": np.interp(t, fine, x), "y": np.interp(t, fine, y),
        "mocap_age": np.zeros_like(t),
        "pose_latency": np.zeros_like(t),
    }  # fmt: skip
    return ticks, e


def test_the_measured_response_is_the_loops_own_at_every_line():
    ticks, e = synthetic_flight(LOOP, HOVER)
    result = analyse(ticks, e, "synthetic")
    for axis in ("roll", "pitch"):
        f = result.frequency_hz[axis]
        expected = LOOP.tilt_response(2 * math.pi * f)
        np.testing.assert_allclose(result.measured[axis], expected, rtol=0.02, atol=0.005)


def test_the_fit_recovers_the_loop_and_the_hover_thrust():
    ticks, e = synthetic_flight(LOOP, HOVER)
    result = analyse(ticks, e, "synthetic")
    fitted = result.model.attitude_loop
    assert fitted.order == 2
    assert fitted.delay == pytest.approx(LOOP.delay, abs=0.003)
    assert fitted.natural_frequency == pytest.approx(LOOP.natural_frequency, rel=0.03)
    assert fitted.damping == pytest.approx(LOOP.damping, rel=0.05)
    assert fitted.gain == pytest.approx(LOOP.gain, rel=0.02)
    assert result.model.hover_thrust == pytest.approx(HOVER, rel=1e-6)
    assert result.thrust_fit.hover_thrust == pytest.approx(HOVER, rel=0.03)
    assert result.thrust_fit.time_constant == pytest.approx(0.05, abs=0.006)
    assert fitted.drag == pytest.approx(LOOP.drag, rel=0.1)


def test_a_first_order_loop_is_fitted_as_first_order():
    loop = AttitudeLoopModel(order=1, delay=0.03, time_constant=0.25, thrust_time_constant=0.02)
    ticks, e = synthetic_flight(loop, 0.6)
    fitted = analyse(ticks, e, "synthetic").model.attitude_loop
    assert fitted.order == 1
    assert fitted.time_constant == pytest.approx(0.25, rel=0.03)
    assert fitted.delay == pytest.approx(0.03, abs=0.003)
