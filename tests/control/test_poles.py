"""Every pole-placement helper: the characteristic polynomial's roots are the requested poles."""

import math

import numpy as np
import pytest

from groundctl.control.poles import (
    bandwidth_gains,
    cfo2_gains,
    cfo3_gains,
    check_euler_stable,
    euler_max_dt,
    hod2_gains,
    hod3_gains,
    ieso_gains,
    mcpcc2_gains,
    monic_roots,
)
from groundctl.control.types import ConfigError


def assert_roots(coefficients, expected):
    roots = np.sort_complex(monic_roots(coefficients))
    expected = np.sort_complex(np.asarray(expected, dtype=complex))
    # A root of multiplicity m is perturbed by ~eps^(1/m) under rounding of the
    # coefficients, so that is the precision root-finding can be held to.
    multiplicity = max(int(np.sum(np.isclose(expected, r))) for r in expected)
    rtol = max(1e-9, 10 * np.finfo(float).eps ** (1 / multiplicity))
    np.testing.assert_allclose(roots, expected, rtol=rtol, atol=0)
    # The polynomial itself is exact to rounding.
    np.testing.assert_allclose(np.poly(expected)[1:].real, coefficients, rtol=1e-12)


@pytest.mark.parametrize("c", [0.7, 5.0, 10.0, 31.4])
def test_hod2_places_c_and_3c(c):
    h1, h2 = hod2_gains(c)
    assert (h1, h2) == pytest.approx((4 * c, 3 * c * c))
    assert_roots([h1, h2], [-c, -3 * c])


@pytest.mark.parametrize("c", [0.7, 10.0, 42.0])
def test_hod3_places_triple_c(c):
    h = hod3_gains(c)
    assert_roots(list(h), [-c, -c, -c])


@pytest.mark.parametrize(("omega", "gamma"), [(3.0, 3.0), (7.3, 3.0), (2.0, 5.0)])
def test_cfo2_places_omega_and_gamma_omega(omega, gamma):
    gain, lam = cfo2_gains(omega, gamma)
    if gamma == 3.0:
        assert (gain, lam) == pytest.approx((4 * omega, 3 * omega / 4))  # eq. (23)
    assert_roots([gain, lam * gain], [-omega, -gamma * omega])


def test_cfo3_alpha4_matches_eq34():
    w = 2.3
    l1, l2, lam = cfo3_gains(w)
    assert (l1, l2, lam) == pytest.approx((9 * w, 12 * w * w, 4 * w / 3))


@pytest.mark.parametrize(("omega", "alpha"), [(2.3, 4.0), (7.3, 4.0), (5.0, 6.0), (1.0, 10.0)])
def test_cfo3_places_omega_and_double_alpha_omega(omega, alpha):
    l1, l2, lam = cfo3_gains(omega, alpha)
    # eq. (28): s³ + l1 s² + (λ l1 + l2) s + λ l2 = (s + ω)(s + αω)²
    assert_roots([l1, lam * l1 + l2, lam * l2], [-omega, -alpha * omega, -alpha * omega])


def test_cfo3_rejects_alpha_below_4():
    with pytest.raises(ConfigError, match="alpha must be >= 4"):
        cfo3_gains(2.3, alpha=3.0)


@pytest.mark.parametrize(("omega", "alpha"), [(3.0, 4.0), (2.3, 5.0)])
def test_ieso_places_poles(omega, alpha):
    le = ieso_gains(omega, alpha)
    if alpha == 4.0:
        assert le == pytest.approx((9 * omega, 24 * omega**2, 16 * omega**3))  # eq. (33)
    assert_roots(list(le), [-omega, -alpha * omega, -alpha * omega])


@pytest.mark.parametrize("count", [2, 3, 4])
def test_bandwidth_gains_are_binomial(count):
    betas = bandwidth_gains(7.0, count)
    assert_roots(betas, [-7.0] * count)


def test_paper_ladrc_eso_is_bandwidth_seven():
    np.testing.assert_allclose(bandwidth_gains(7.0, 2), [14.0, 49.0])


@pytest.mark.parametrize(("a1", "a2"), [(2.0, 8.0), (8 - 4 * math.sqrt(3), 8 + 4 * math.sqrt(3))])
def test_mcpcc2_gains(a1, a2):
    k1, k2 = mcpcc2_gains(a1, a2)
    assert_roots([k2, k1], [-a1, -a2])


def test_paper_attitude_gains_are_poles_8_pm_4sqrt3():
    k1, k2 = mcpcc2_gains(8 - 4 * math.sqrt(3), 8 + 4 * math.sqrt(3))
    assert (k1, k2) == pytest.approx((16.0, 16.0))


def test_euler_bound_real_poles():
    # Real pole p: stable iff |p| dt < 2.
    assert euler_max_dt([-40.0]) == pytest.approx(0.05)
    check_euler_stable("x", [-40.0], 0.0499)
    with pytest.raises(ConfigError, match=r"dt < .*0\.05"):
        check_euler_stable("x", [-40.0], 0.0501)


def test_euler_bound_complex_poles():
    p = complex(-16.87, 73.04)
    bound = 2 * abs(p.real) / abs(p) ** 2
    check_euler_stable("neso", [p, p.conjugate()], bound * 0.999)
    with pytest.raises(ConfigError, match="unstable"):
        check_euler_stable("neso", [p, p.conjugate()], bound * 1.001)


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan"), float("inf")])
def test_euler_check_rejects_bad_dt(dt):
    with pytest.raises(ConfigError, match="dt"):
        check_euler_stable("x", [-1.0], dt)


def test_euler_check_rejects_unstable_continuous_poles():
    with pytest.raises(ConfigError, match="negative real part"):
        check_euler_stable("x", [0.5, -1.0], 0.01)
