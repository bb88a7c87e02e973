"""Every outer-loop controller behind one interface, on the same plant (eq. 1)."""

import numpy as np
import pytest

from groundctl.bench.design_model import STANDARD_VEHICLE, STEADY_WIND, circle, fly_design_model
from groundctl.control.baselines.nlmpc import NLMPCConfig, NLMPCPositionController
from groundctl.control.baselines.px4_pid import constrain_xy
from groundctl.control.registry import CONTROLLERS, make_config, make_controller
from groundctl.control.types import ConfigError, Reference

MODEL = STANDARD_VEHICLE
DISTURBANCE = STEADY_WIND  # m/s²: a steady wind force and a lift change
SETTLE_S = {"px4-pid": 60.0}  # PX4's velocity integrator (I = 0.4) is the slowest


OFFSET_FREE_NLMPC = make_config("nlmpc", {"offset_free": True, "reference_acceleration": True})
PX4_PID_WITH_A_D = make_config("px4-pid", {"reference_acceleration": True})


def fly(name, t_end, disturbance, reference_at, config=None):
    flight = fly_design_model(name, t_end, disturbance, reference_at, config=config)
    return flight.errors, flight.outputs


def hover(t):
    return Reference(np.array([0.0, 0.0, -1.0]))


@pytest.mark.parametrize(
    ("name", "config"),
    [(n, None) for n in CONTROLLERS if n != "nlmpc"] + [("nlmpc", OFFSET_FREE_NLMPC)],
)
def test_controller_rejects_a_constant_disturbance(name, config):
    t_on, t_end = 2.0, 2.0 + SETTLE_S.get(name, 25.0)
    errors, outputs = fly(name, t_end, lambda t: DISTURBANCE * (t >= t_on), hover, config)
    assert np.max(np.abs(errors)) < 1.0, "stays near the hover point throughout"
    final = np.abs(errors[-1])
    assert np.all(final < 5e-3), f"residual position error {final} m"
    setpoint = outputs[-1].setpoint
    assert 0.12 < setpoint.thrust < 1.0 and not setpoint.tilt_limited


@pytest.mark.parametrize(
    ("name", "config"),
    [(n, None) for n in ("cfo-mcpcc", "ieso-mcpcc", "ladrc", "nladrc")]
    + [("nlmpc", OFFSET_FREE_NLMPC)],
)
def test_observer_estimate_converges_to_the_lumped_disturbance(name, config):
    """f̂ is the unknown f_u of eq. (6) — the same for every observer. Along z it is the
    applied disturbance; along x, y the model b = −g (eq. 6) takes T/m = g, while in the
    steady hover (T/m) u = d, so f_u = d − (T/m − g) u = d·g/(T/m)."""
    errors, outputs = fly(name, 30.0, lambda t: DISTURBANCE, hover, config)
    estimates = np.array([out.internals.f_hat for out in outputs[-10:]])
    spread = np.ptp(estimates, axis=0)
    assert np.all(spread < 1e-3)
    # z: exactly the disturbance; x, y: disturbance scaled by the thrust-model error.
    assert estimates[-1, 2] == pytest.approx(DISTURBANCE[2], abs=2e-3)
    sp = outputs[-1].setpoint
    thrust_accel = sp.thrust * MODEL.max_thrust / MODEL.mass
    expected_xy = DISTURBANCE[:2] * MODEL.gravity / thrust_accel
    np.testing.assert_allclose(estimates[-1, :2], expected_xy, atol=2e-3)


@pytest.mark.parametrize("name", ["px4-pid", "nlmpc"])
def test_no_disturbance_estimate_without_an_observer(name):
    _, outputs = fly(name, 1.0, lambda t: np.zeros(3), hover)
    assert np.all(np.isnan(outputs[-1].internals.f_hat))


def test_table_3s_nlmpc_holds_a_constant_disturbance_off_by_d_over_its_position_gain():
    """Without an offset-free estimate the unconstrained MPC is the linear feedback
    a = −K_p e_p − K_v e_v (the first row of −H⁻¹F), so a constant d along z settles
    where K_p e_z = d."""
    controller = NLMPCPositionController(NLMPCConfig(), MODEL, 0.01)
    k_p = (controller.hessian_inv @ controller.gain_e0)[0, 0]
    errors, _ = fly("nlmpc", 40.0, lambda t: DISTURBANCE, hover)
    assert errors[-1, 2] == pytest.approx(DISTURBANCE[2] / k_p, rel=0.02)


def circle_rmse(name, config=None):
    return fly_design_model(name, 40.0, lambda t: DISTURBANCE, circle, config=config).rmse()


def test_ladrc_lags_the_circle_exactly_as_its_published_gains_predict():
    """With the ESO cancelling the disturbance, eq. (48) leaves
    p/p_d = k_A1 k_A2 / (s² + k_A2 s + k_A1 k_A2): no velocity feed-forward, so a circle
    of radius R at rate Ω is followed with error R·|1 − H(jΩ)| (0.973 m at R = 1, Ω = 0.5)."""
    k1, k2, s = 0.3, 2.0, 0.5j
    lag = abs(1 - k1 * k2 / (s * s + k2 * s + k1 * k2))
    assert circle_rmse("ladrc") == pytest.approx(lag, rel=0.01)


@pytest.mark.parametrize(
    ("name", "config"),
    [("ieso-mcpcc", None), ("nladrc", None), ("nlmpc", OFFSET_FREE_NLMPC),
     ("px4-pid", PX4_PID_WITH_A_D)],
)  # fmt: skip
def test_controller_tracks_a_circle_under_wind(name, config):
    # All of these use the reference velocity (feed-forward or TD), and the baselines
    # here are given the reference's acceleration too: an order of magnitude below a 1 m
    # circle's radius, on the design model.
    assert circle_rmse(name, config) < 0.1


def test_the_reference_acceleration_is_what_the_a_d_variants_gain():
    """Given only p_d and v_d, as MCPCC is, NLMPC and PX4-PID lag the circle's 0.25 m/s²
    of centripetal acceleration: the literal rows are worse than the variants."""
    assert circle_rmse("px4-pid") > 1.5 * circle_rmse("px4-pid", PX4_PID_WITH_A_D)
    with_a_d = make_config("nlmpc", {"reference_acceleration": True})
    assert circle_rmse("nlmpc") > circle_rmse("nlmpc", with_a_d)


def test_ladrc_with_velocity_feedforward_follows_the_circle_without_the_lag():
    """The labelled variant: k_A1 (p_d − p) + v_d inside leaves the error
    e/p_d = s²/(s² + k_A2 s + k_A1 k_A2), R·|e/p_d| at s = jΩ (0.236 m at R 1, Ω 0.5)
    instead of eq. (48)'s 0.973 m."""
    k1, k2, s = 0.3, 2.0, 0.5j
    lag = abs(s * s / (s * s + k2 * s + k1 * k2))
    config = make_config("ladrc", {"velocity_feedforward": True})
    assert circle_rmse("ladrc", config) == pytest.approx(lag, rel=0.02)


def test_cfo_mcpcc_tracks_the_circle_tightly():
    # On its own design model CFO-MCPCC should sit far below the paper's flight result
    # (0.045 m 3-D RMSE with a payload): feed-forward, HOD and f̂ leave only lags.
    assert circle_rmse("cfo-mcpcc") < 0.1 * 0.045


def test_registry_names_and_defaults():
    assert list(CONTROLLERS) == ["cfo-mcpcc", "ieso-mcpcc", "ladrc", "nladrc", "nlmpc", "px4-pid"]
    assert make_config("cfo-mcpcc").k_p == (0.5, 0.5, 5.5)  # Table 2
    assert make_config("ladrc").eso_betas == (14.0, 49.0)
    assert make_config("nladrc").beta03 == 2000.0  # Table 3
    assert make_config("nlmpc").horizon == 10
    assert make_config("px4-pid").xy_vel_p == 1.8  # MPC_XY_VEL_P_ACC


def test_overrides_are_applied_and_validated():
    config = make_config("cfo-mcpcc", {"observer_omega": [4, 4, 4], "limits": {"max_tilt": 0.5}})
    assert config.observer_omega == (4, 4, 4) and config.limits.max_tilt == 0.5
    with pytest.raises(ConfigError, match=r"unknown parameter.*omega_typo.*valid: k_p"):
        make_config("cfo-mcpcc", {"omega_typo": 3})
    with pytest.raises(ConfigError, match=r"limits.*unknown parameter.*tilt"):
        make_config("ladrc", {"limits": {"tilt": 1}})
    with pytest.raises(ConfigError, match="k_v must be > 0"):
        make_config("ieso-mcpcc", {"k_v": [6, -6, 6]})
    with pytest.raises(ConfigError, match="unknown controller 'pid'; known: cfo-mcpcc"):
        make_config("pid")


def test_configuration_past_the_euler_bound_is_rejected_at_build():
    with pytest.raises(
        ConfigError, match=r"cfo-mcpcc at 100 Hz: CFO2 \(omega = 70, gamma = 3\): .*unstable"
    ):
        make_controller("cfo-mcpcc", MODEL, 0.01, make_config("cfo-mcpcc", {"observer_omega": 70}))
    with pytest.raises(ConfigError, match=r"nladrc at 100 Hz: NESO .*needs dt < .* = 0\.006005 s"):
        make_controller("nladrc", MODEL, 0.01)
    make_controller("nladrc", MODEL)  # its registered 250 Hz is fine


def test_nlmpc_solution_satisfies_the_box_qp_optimality_conditions():
    controller = NLMPCPositionController(NLMPCConfig(), MODEL, 0.01)
    rng = np.random.default_rng(3)
    for scale in (0.01, 1.0, 20.0):  # from no active bound to most bounds active
        e0 = rng.normal(0, scale, (3, 2))
        a_ref = rng.normal(0, 1, 3)
        plan = controller.solve(e0, a_ref)
        gradient = plan @ controller.hessian + (
            e0 @ controller.gain_e0.T - a_ref[:, None] * controller.gain_ref[None, :]
        )
        lo, hi = plan <= -5.0 + 1e-9, plan >= 5.0 - 1e-9
        free = ~(lo | hi)
        tol = 1e-4 * max(1.0, float(np.max(np.abs(gradient))))
        assert np.all(np.abs(gradient[free]) < tol)
        assert np.all(gradient[lo] > -tol) and np.all(gradient[hi] < tol)
        assert np.all((plan >= -5.0) & (plan <= 5.0))


def test_px4_constrain_xy_prioritises_the_position_term():
    np.testing.assert_allclose(constrain_xy((1.0, 0.0), (0.0, 1.0), 5), [1, 1])
    np.testing.assert_allclose(constrain_xy((6.0, 0.0), (0.0, 1.0), 5), [5, 0])
    out = constrain_xy((3.0, 0.0), (0.0, 10.0), 5)
    np.testing.assert_allclose(out, [3, 4])
