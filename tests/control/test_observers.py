"""Observer error types (DESIGN 3.4), checked against exact closed forms.

The steady-state errors of the forward-Euler observers for polynomial disturbances were
derived by undetermined coefficients (the observer state is a polynomial in t once the
transient has decayed), with the plant sampled exactly. Their continuous-time limits are
the textbook results: CFO3 has zero error for a parabola (Type III), the LESO's error
ramps at 6a/ω; CFO2 and the IESO have zero error for a ramp (Type II), the LESO lags by
2a/ω; the IESO's parabola error is the constant 2a·l_e1/l_e3. What remains at finite dt
is the one-sample residual, −ḟ·dt for CFO3 and −ḟ·dt/2 for CFO2/IESO.
"""

import numpy as np
import pytest

from groundctl.control.observers import CFO2, CFO3, IESO, LESO, NESO, OnRate, fal
from groundctl.control.types import ConfigError

A = 1.0  # disturbance coefficient
SETTLED = 30.0
"""ω·t after which the transient of the slowest (at most double) pole, ~(1 + ωt)e^(−ωt),
is below 1e-11: from there the error is the steady-state closed form alone."""
RNG = np.random.default_rng(7)


def run_second_order(observer, dt, t_end, a=A, measure_rate=True):
    """Double integrator ẍ = a t² (u = 0), states sampled exactly; returns t, f − f̂."""
    ts = np.arange(round(t_end / dt) + 1) * dt
    errors = np.empty_like(ts)
    for k, t in enumerate(ts):
        x1, x2 = a * t**4 / 12, a * t**3 / 3
        if measure_rate:
            errors[k] = a * t**2 - observer.estimate(x1, x2)
            observer.advance(dt, x1, x2, 0.0)
        else:
            errors[k] = a * t**2 - observer.estimate(x1)
            observer.advance(dt, x1, 0.0)
    return ts, errors


def run_first_order(observer, dt, t_end, f, y, inputs=None):
    """ẏ = f(t) + u_k with u_k held over each step; returns t, f − f̂."""
    ts = np.arange(round(t_end / dt) + 1) * dt
    errors = np.empty_like(ts)
    integral_u = 0.0
    for k, t in enumerate(ts):
        u = 0.0 if inputs is None else inputs[k]
        y_k = y(t) + integral_u
        errors[k] = f(t) - observer.estimate(y_k)
        observer.advance(dt, y_k, u)
        integral_u += u * dt
    return ts, errors


@pytest.mark.parametrize("dt", [1e-3, 2e-3])
def test_cfo3_parabolic_disturbance_leaves_one_sample_residual(dt):
    omega = 20.0
    ts, err = run_second_order(CFO3(omega, dt), dt, 4.0)
    late = ts > SETTLED / omega
    f_dot = 2 * A * ts[late]
    exact = -f_dot * dt + 3 * A * dt / (4 * omega) - 7 * A * dt**2 / 6
    np.testing.assert_allclose(err[late], exact, rtol=0, atol=1e-9)
    # …which is the one-sample residual −ḟ·dt up to terms that do not grow with t.
    assert np.all(np.abs(err[late] + f_dot * dt) <= A * dt / omega)


def test_leso3_error_ramps_with_slope_6a_over_omega():
    omega, dt = 20.0, 1e-3
    ts, err = run_second_order(LESO.bandwidth(omega, 2, dt), dt, 5.0, measure_rate=False)
    late = ts > 2 * SETTLED / omega  # triple pole: (ωt)² e^(−ωt) needs longer
    t = ts[late]
    exact = t * (6 * A / omega - 2 * A * dt) - 12 * A / omega**2 + 9 * A * dt / omega
    exact -= 7 * A * dt**2 / 6
    np.testing.assert_allclose(err[late], exact, rtol=0, atol=1e-8)
    slope = np.polyfit(t, err[late], 1)[0]
    assert slope == pytest.approx(6 * A / omega, rel=omega * dt)  # Euler: −2a·dt of 6a/ω
    # The CFO3 under the same disturbance does not ramp at all.
    _, cfo_err = run_second_order(CFO3(omega, dt), dt, 5.0)
    assert np.max(np.abs(cfo_err[late])) < 0.02 * np.max(np.abs(err[late]))


@pytest.mark.parametrize("omega", [3.0, 10.0])
def test_cfo2_tracks_ramp_with_half_sample_residual(omega):
    dt = 1e-3
    ts, err = run_first_order(
        CFO2(omega, dt), dt, 12.0, lambda t: 3 * A * t, lambda t: 1.5 * A * t**2
    )
    late = ts > SETTLED / omega
    np.testing.assert_allclose(err[late], -3 * A * dt / 2, rtol=0, atol=1e-9)


@pytest.mark.parametrize("omega", [3.0, 10.0])
def test_leso2_lags_ramp_by_2a_over_omega(omega):
    dt = 1e-3
    ts, err = run_first_order(
        LESO.bandwidth(omega, 1, dt), dt, 12.0, lambda t: 3 * A * t, lambda t: 1.5 * A * t**2
    )
    late = ts > SETTLED / omega
    slope = 3 * A
    np.testing.assert_allclose(err[late], 2 * slope / omega - slope * dt / 2, rtol=0, atol=1e-8)


def test_ieso_is_type_two():
    omega, dt = 3.0, 1e-3
    ts, err = run_first_order(IESO(omega, dt), dt, 14.0, lambda t: A * t, lambda t: A * t**2 / 2)
    late = ts > SETTLED / omega
    np.testing.assert_allclose(err[late], -A * dt / 2, rtol=0, atol=1e-9)
    # Parabola: constant error 2a·l_e1/l_e3 = 9a/(8ω²) plus the Euler residual −ḟ·dt/2.
    ts, err = run_first_order(IESO(omega, dt), dt, 14.0, lambda t: A * t**2, lambda t: A * t**3 / 3)
    t = ts[late]
    exact = 9 * A / (8 * omega**2) - A * dt * t - A * dt**2 / 3
    np.testing.assert_allclose(err[late], exact, rtol=0, atol=1e-8)


@pytest.mark.parametrize(
    "make",
    [lambda dt: CFO2(4.0, dt), lambda dt: IESO(4.0, dt), lambda dt: LESO.bandwidth(4.0, 1, dt)],
)
def test_known_input_is_removed_exactly(make):
    """The observers are fed b·u of the applied input: it must not leak into f̂."""
    dt, t_end = 1e-3, 6.0
    n = round(t_end / dt) + 1
    inputs = RNG.uniform(-5, 5, n)
    f, y = (lambda t: 2.0 + 0.5 * t), (lambda t: 2.0 * t + 0.25 * t**2)
    _, with_u = run_first_order(make(dt), dt, t_end, f, y, inputs)
    _, without_u = run_first_order(make(dt), dt, t_end, f, y)
    np.testing.assert_allclose(with_u, without_u, rtol=0, atol=1e-9)


def test_cfo3_constant_disturbance_with_input_is_exact():
    """ÿ = f + b u with constant f, and a ramping rate: Euler CFO3 converges to f exactly."""
    dt, omega, f, b = 1e-3, 20.0, -3.0, 2.0
    obs = CFO3(omega, dt)
    x1 = x2 = 0.0
    for _ in range(3000):
        f_hat = obs.estimate(x1, x2)
        u = 0.5
        obs.advance(dt, x1, x2, b * u)
        x1, x2 = x1 + x2 * dt + (f + b * u) * dt**2 / 2, x2 + (f + b * u) * dt
    assert f_hat == pytest.approx(f, abs=1e-9)


def test_on_rate_runs_ieso_on_the_rate_channel():
    dt = 1e-3
    wrapped, bare = OnRate(IESO(3.0, dt)), IESO(3.0, dt)
    for k in range(2000):
        t = k * dt
        rate = np.sin(t)
        assert wrapped.estimate(123.0, rate) == bare.estimate(rate)
        wrapped.advance(dt, 123.0, rate, 0.1)
        bare.advance(dt, rate, 0.1)


def test_fal_is_continuous_and_linear_inside_delta():
    delta = 0.01
    for alpha in (0.25, 0.5, 1.0, 1.5):
        inside, outside = (
            fal(np.array([delta]), alpha, delta),
            fal(np.array([delta * (1 + 1e-12)]), alpha, delta),
        )
        assert inside == pytest.approx(outside, rel=1e-9)
        e = np.linspace(-delta, delta, 11)
        np.testing.assert_allclose(fal(e, alpha, delta), e * delta ** (alpha - 1))
    assert fal(np.array([-4.0]), 0.5, delta) == pytest.approx(-2.0)


def test_neso_estimates_constant_disturbance():
    dt, f = 0.002, 1.7
    neso = NESO(45.0, 600.0, 2000.0, 0.01, dt)
    neso.reset(np.zeros(1))
    p = v = 0.0
    for _ in range(int(10 / dt)):
        neso.advance(dt, np.array([p]), np.array([0.0]))
        p, v = p + v * dt + f * dt**2 / 2, v + f * dt
    z1, z2, z3 = neso.estimate()
    assert z3[0] == pytest.approx(f, rel=1e-3)
    assert z2[0] == pytest.approx(v, rel=1e-4)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            lambda: CFO3(2.3, 0.5 / 2.3 + 1e-6),
            r"CFO3 \(omega_c = 2.3, alpha = 4\): forward Euler is unstable",
        ),
        (
            lambda: CFO2(3.0, 2 / 3 / 3.0 + 1e-6),
            r"CFO2 \(omega = 3, gamma = 3\): forward Euler is unstable",
        ),
        (
            lambda: IESO(3.0, 0.5 / 3.0 + 1e-6),
            r"IESO \(omega_e = 3, alpha = 4\): forward Euler is unstable",
        ),
        (
            lambda: LESO.bandwidth(7.0, 1, 2 / 7.0 + 1e-6),
            r"LESO2 \(betas = \[14, 49\]\): forward Euler is unstable",
        ),
        (
            lambda: NESO(45.0, 600.0, 2000.0, 0.01, 0.01),
            r"NESO .*betas = \[45, 600, 2000\], delta = 0.01\): .*unstable at dt = 0.01",
        ),
        (lambda: CFO2(-3.0, 0.01), "omega must be > 0"),
        (lambda: CFO3(float("nan"), 0.01), "omega_c must be finite"),
        (lambda: IESO(0.0, 0.01), "omega_e must be > 0"),
        (lambda: LESO([14.0, -49.0], 0.01), "β must be finite and > 0"),
        (lambda: CFO2(3.0, 0.0), "dt must be a finite step"),
    ],
)
def test_invalid_configurations_are_rejected_naming_the_parameter(make, message):
    with pytest.raises(ConfigError, match=message):
        make()


def test_euler_bounds_match_design():
    """DESIGN 3.4: CFO3 and IESO ω·dt < 0.5, CFO2 ω·dt < 2/3, LESO ω_o·dt < 2."""
    w = 5.0
    assert CFO3(w, 0.01).max_dt * w == pytest.approx(0.5, rel=1e-6)
    assert IESO(w, 0.01).max_dt * w == pytest.approx(0.5, rel=1e-6)
    assert CFO2(w, 0.01).max_dt * w == pytest.approx(2 / 3, rel=1e-9)
    assert LESO.bandwidth(w, 2, 0.01).max_dt * w == pytest.approx(2.0, rel=1e-4)


def test_step_rejects_dt_past_the_bound():
    obs = CFO2(3.0, 0.01)
    with pytest.raises(ValueError, match="stability bound"):
        obs.advance(0.3, 0.0, 0.0)
