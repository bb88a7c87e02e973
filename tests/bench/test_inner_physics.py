"""The inner-loop experiments discriminate for the reason the physics gives: the swinging
load of payload-roll reaches CFO3 and the IESO at √(g/L) and 2√(g/L), where their error
transfers differ."""

import math

import numpy as np
import pytest

from groundctl.bench.paper import run_inner
from groundctl.bench.scenarios import load_scenario
from groundctl.control.poles import cfo3_gains, ieso_gains
from groundctl.control.types import G


def cfo3_error(omega, omega_c):
    """|f̃/f| of CFO3 (eq. 24): s³/(s³ + l1 s² + (l2 + λ l1) s + λ l2) at s = jω."""
    l1, l2, lam = (float(v) for v in cfo3_gains(omega_c))
    s = 1j * omega
    return abs(s**3 / (s**3 + l1 * s**2 + (l2 + lam * l1) * s + lam * l2))


def ieso_error(omega, omega_e):
    """|f̃/f| of the IESO (eq. 25): s²(s + l_e1)/(s³ + l_e1 s² + l_e2 s + l_e3)."""
    le1, le2, le3 = (float(v) for v in ieso_gains(omega_e))
    s = 1j * omega
    return abs(s**2 * (s + le1) / (s**3 + le1 * s**2 + le2 * s + le3))


def test_the_papers_bandwidth_gives_the_error_transfers_the_issue_quotes():
    omega_n = math.sqrt(G / 0.4)
    assert omega_n == pytest.approx(4.95, abs=0.01)
    assert cfo3_error(omega_n, 2.3) == pytest.approx(0.20, abs=0.01)
    assert ieso_error(omega_n, 2.3) == pytest.approx(0.88, abs=0.01)


def line_amplitudes(t, x, omegas):
    """Amplitude of ``x`` at each of ``omegas`` (rad/s), least squares beside a drift."""
    columns = [np.ones_like(t), t - t.mean()]
    columns += [f(w * t) for w in omegas for f in (np.sin, np.cos)]
    c = np.linalg.lstsq(np.stack(columns, axis=1), x, rcond=None)[0][2:]
    return np.hypot(c[0::2], c[1::2])


def test_payload_roll_f_hat_errors_differ_by_the_factor_the_swinging_load_predicts():
    """The load let go at β0 swings at ω = √(g/L)(1 − β0²/16); its pull reaches the roll
    axis at ω and 2ω, the stand's gravity moment at the roll reference's ω_r. At each of
    these lines each observer's error over the disturbance is its analytic error transfer
    (±30 %), so at the swing, where the paper's claim lives, IESO's error is 0.88/0.20 =
    4.3 × CFO3's relative to the same disturbance. (Their f_true differ in scale: with
    Table 4's coefficients by method the IESO's mixer gives 2.79 × the torque its model
    assumes, so its lumped disturbance is the moment / 2.79.)"""
    scenario = load_scenario("payload-roll")
    length = scenario.options["side_payload"][1]
    beta0 = math.radians(scenario.options["payload_release_deg"])
    swing = math.sqrt(G / length) * (1 - beta0**2 / 16)
    omegas = np.array([2 * math.pi / scenario.options["roll_period_s"], swing, 2 * swing])
    relative = {}
    for name, error in (("cfo-mcpcc", cfo3_error), ("ieso-mcpcc", ieso_error)):
        run = run_inner(scenario, name, seed=0)
        assert not run.lost_control
        t, f_hat, f_true = (run.trace[k] for k in ("t", "f_hat", "f_true"))
        ok = np.isfinite(f_true[:, 0]) & np.isfinite(f_hat[:, 0])
        f = line_amplitudes(t[ok], f_true[ok, 0], omegas)
        e = line_amplitudes(t[ok], f_hat[ok, 0] - f_true[ok, 0], omegas)
        relative[name] = e / f
        np.testing.assert_allclose(relative[name], [error(w, 2.3) for w in omegas], rtol=0.3)
    at_swing = relative["ieso-mcpcc"][1] / relative["cfo-mcpcc"][1]
    assert at_swing == pytest.approx(ieso_error(swing, 2.3) / cfo3_error(swing, 2.3), rel=0.3)
