"""HOD2/HOD3 derivative estimates of a sine, and Han's tracking differentiator."""

import numpy as np
import pytest

from groundctl.control.differentiators import HOD2, HOD3, HanTD, fhan
from groundctl.control.poles import hod2_gains, hod3_gains

OMEGA = 1.3  # rad/s, test sine


def hod_state_space(h):
    """Continuous (A, B) and output rows (C, D) for ŷ, ŷ̇, ŷ̈ of the HOD with gains h."""
    n = len(h)
    a = np.zeros((n, n))
    a[:, 0] = -np.asarray(h)
    a[: n - 1, 1:] = np.eye(n - 1)
    b = np.asarray(h, dtype=float)
    rows = [(np.eye(n)[0], 0.0)]  # ŷ = z1
    for i in range(n - 1):  # ŷ⁽ⁱ⁺¹⁾ = z_{i+2} + h_{i+1} (y − z1)
        c = np.eye(n)[i + 1] - h[i] * np.eye(n)[0]
        rows.append((c, h[i]))
    return a, b, rows


def continuous_response(h, omega):
    a, b, rows = hod_state_space(h)
    x = np.linalg.solve(1j * omega * np.eye(len(h)) - a, b)
    return np.array([c @ x + d for c, d in rows])


def discrete_response(h, omega, dt):
    """Frequency response of the forward-Euler update at z = e^{jΩdt}."""
    a, b, rows = hod_state_space(h)
    z = np.exp(1j * omega * dt)
    x = np.linalg.solve(z * np.eye(len(h)) - (np.eye(len(h)) + dt * a), dt * b)
    return np.array([c @ x + d for c, d in rows])


def simulated_response(hod, dt, t_end):
    """Steady-state complex gain of each output for y = sin(Ωt), by least squares."""
    ts = np.arange(round(t_end / dt)) * dt
    outputs = np.array([hod.step(dt, np.sin(OMEGA * t)) for t in ts])
    late = ts > t_end / 2
    basis = np.column_stack([np.sin(OMEGA * ts[late]), np.cos(OMEGA * ts[late])])
    gains = []
    for k in range(outputs.shape[1]):
        (s, c), *_ = np.linalg.lstsq(basis, outputs[late, k], rcond=None)
        gains.append(s + 1j * c)  # output = Re(G e^{jΩt}) with input sin(Ωt) = Re(−j e^{jΩt})
    return np.array(gains)


@pytest.mark.parametrize(("cls", "gains", "c"), [(HOD2, hod2_gains, 5.0), (HOD3, hod3_gains, 10.0)])
def test_hod_sine_derivatives_have_the_predicted_lag(cls, gains, c):
    dt = 1e-3
    h = [float(g) for g in gains(c)]
    measured = simulated_response(cls(c, dt), dt, 12.0)
    # The implementation is exactly the Euler discretisation of eq. (35):
    np.testing.assert_allclose(measured, discrete_response(h, OMEGA, dt), rtol=1e-9, atol=1e-12)
    # …which converges to the continuous transfer function at first order in dt.
    continuous = continuous_response(h, OMEGA)
    deviation = [
        np.max(np.abs(discrete_response(h, OMEGA, step) - continuous))
        for step in (dt, dt / 2, dt / 4)
    ]
    assert deviation[0] / deviation[1] == pytest.approx(2.0, rel=0.05)
    assert deviation[1] / deviation[2] == pytest.approx(2.0, rel=0.05)
    # Relative to the true k-th derivative, each estimate has the gain and phase of
    # H_k(jΩ)/(jΩ)^k (a lag, or for HOD3's low orders a slight lead: H ≈ 1 − s³/(s + c)³).
    true = np.array([(1j * OMEGA) ** k for k in range(len(h))])
    predicted = continuous / true
    assert np.all(np.abs(np.angle(predicted)) < np.pi / 4)
    np.testing.assert_allclose(measured / true, predicted, atol=10 * deviation[0])


def test_hod2_tracks_ramp_derivative_exactly():
    """Type II: the derivative of a ramp is estimated without steady-state error."""
    dt, slope = 1e-3, 0.7
    hod = HOD2(5.0, dt)
    for k in range(8000):
        _, rate = hod.step(dt, slope * k * dt)
    assert rate == pytest.approx(slope, abs=1e-12)


def test_hod3_tracks_parabola_derivatives_exactly():
    dt, a = 1e-3, 0.4
    hod = HOD3(10.0, dt)
    for k in range(6000):
        t = k * dt
        value, rate, accel = hod.step(dt, a * t * t)
    # Euler residuals are exact polynomials in dt; as dt → 0 these tend to 2at and 2a.
    assert accel == pytest.approx(2 * a, abs=1e-9)
    assert rate == pytest.approx(2 * a * t + a * dt, abs=1e-9)


def test_fhan_is_time_optimal_bang_bang_with_bound_r():
    r, h = 100.0, 0.01
    x = np.linspace(-2, 2, 401)
    u = fhan(x, np.zeros_like(x), r, h)
    assert np.all(np.abs(u) <= r + 1e-9)
    assert np.all(np.sign(u[x > 0.01]) == -1) and np.all(np.sign(u[x < -0.01]) == 1)
    assert fhan(np.array([0.0]), np.array([0.0]), r, h)[0] == 0.0


def test_han_td_reaches_a_step_in_near_minimum_time_without_overshoot():
    r, dt = 100.0, 0.001
    td = HanTD(r, h0=dt, dt=dt)
    td.reset(np.zeros(1))
    values, rates = [], []
    for _ in range(1000):
        v1, v2 = td.step(dt, np.ones(1))
        values.append(v1[0])
        rates.append(v2[0])
    values, rates = np.array(values), np.array(rates)
    accel = np.diff(rates) / dt
    assert np.max(np.abs(accel)) <= r * (1 + 1e-9)
    assert values.max() <= 1.0 + 1e-3
    t_min = 2 * np.sqrt(1.0 / r)  # bang-bang with |a| ≤ r over a unit step
    tolerance = 1e-3
    settle = np.argmax(np.abs(values - 1.0) < tolerance) * dt
    # Decelerating at r, the last `tolerance` of the way takes sqrt(2·tolerance/r).
    assert t_min - np.sqrt(2 * tolerance / r) - dt <= settle <= 1.2 * t_min
