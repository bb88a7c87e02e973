"""MCPCC on the paper's plant forms, eq. (6) and (7), with constant + ramp disturbances."""

import math

import numpy as np
import pytest

from groundctl.control.attitude import AttitudeMCPCC, AttitudeMCPCCConfig
from groundctl.control.differentiators import HOD2, HOD3
from groundctl.control.laws import mcpcc_first_order, mcpcc_second_order
from groundctl.control.observers import CFO2, CFO3
from groundctl.control.rotations import wrap_angle
from sim_bridge.dynamics.paper_plants import SecondOrderPlant

DT = 1e-3
G = 9.80665


def run_velocity_loop(use_f_hat, disturbance, t_end=12.0, k=6.0, e0=0.0, omega=3.0):
    """Eq. (6), z axis (b = −1/m, f_k = g): ẏ = g + f(t) + b u, reference v_d = 0.2 t."""
    b, f_k = -1 / 2.125, G
    hod, cfo = HOD2(5.0, DT), CFO2(omega, DT)
    hod.reset(0.0, 0.2)
    v = e0
    cfo.reset(v)
    errors = []
    for n in range(int(t_end / DT)):
        t = n * DT
        ref = 0.2 * t
        _, ref_rate = hod.step(DT, ref)
        f_hat = cfo.estimate(v) if use_f_hat else 0.0
        u = mcpcc_first_order(k, ref - v, ref_rate, f_hat, f_k, b)
        cfo.advance(DT, v, b * u + f_k)
        errors.append(ref - v)
        # ZOH input, exact integral of the polynomial disturbance over the step
        v += (f_k + b * u) * DT + disturbance(t + DT) - disturbance(t)
    return np.arange(len(errors)) * DT, np.array(errors)


def const_plus_ramp_integral(t):
    return 2.0 * t + 0.25 * t * t  # ∫ (2 + 0.5 t) dt


def test_velocity_mcpcc_with_cfo2_rejects_constant_plus_ramp():
    ts, err = run_velocity_loop(True, const_plus_ramp_integral)
    late = ts > 8.0  # slowest pole ω = 3: the transient is down by e^(−24)
    # CFO2's estimate f(t_k) + ḟ·dt/2 is exactly the step average of the ramp, which is
    # what the held input must cancel: the tracking error vanishes, not just shrinks.
    assert np.max(np.abs(err[late])) < 1e-8
    ts, bare = run_velocity_loop(False, const_plus_ramp_integral)
    # Without f̂ the error is the disturbance over k: (2 + 0.5 t)/6, growing with t.
    np.testing.assert_allclose(bare[late], -(2 + 0.5 * ts[late]) / 6 + 0.5 / 36, rtol=2e-3)


def test_velocity_error_dynamics_are_the_designed_pole():
    """No disturbance, initial error: e_n = (1 − k dt)^n e0 exactly — the Euler image of
    ė = −k e (eq. 12) — which is e^{−kt} e0 as dt → 0."""
    k, e0 = 6.0, 0.5
    ts, err = run_velocity_loop(True, lambda t: 0.0, t_end=2.0, k=k, e0=-e0)
    n = np.arange(len(ts))
    np.testing.assert_allclose(err, e0 * (1 - k * DT) ** n, rtol=1e-9, atol=1e-15)
    assert np.max(np.abs(err - e0 * np.exp(-k * ts))) < k * DT * e0


def run_angle_loop(use_f_hat, disturbance, y0=0.0, t_end=10.0, k1=16.0, k2=16.0, dt=DT, slope=0.1):
    """Eq. (7): ÿ = f(t) + u/I, HOD3 on y_d = slope·t, CFO3 on (y, ẏ), eq. (40)."""
    inertia = 0.02145
    plant = SecondOrderPlant(np.array([1 / inertia]), disturbance, np.array([y0]), np.zeros(1))
    hod, cfo = HOD3(10.0, dt), CFO3(2.3, dt)
    hod.reset(0.0)
    cfo.reset(plant.position, plant.rate)
    errors = []
    for n in range(round(t_end / dt)):
        ref, ref_rate, ref_accel = hod.step(dt, np.array([slope * n * dt]))
        y, rate = plant.position, plant.rate
        f_hat = cfo.estimate(y, rate) if use_f_hat else 0.0
        u = mcpcc_second_order(k1, k2, ref - y, ref_rate - rate, ref_accel, f_hat, 1 / inertia)
        cfo.advance(dt, y, rate, u / inertia)
        errors.append(float((ref - y)[0]))
        plant.step(dt, u)
    return np.arange(len(errors)) * dt, np.array(errors)


def test_attitude_mcpcc_with_cfo3_rejects_constant_plus_ramp():
    disturbance = lambda t: np.array([5.0 + 2.0 * t])  # rad/s², e.g. a payload torque
    ts, err = run_angle_loop(True, disturbance, t_end=12.0)
    late = ts > 8.0
    ts_bare, bare = run_angle_loop(False, disturbance, t_end=12.0)
    # With f̂ the error is the observer's O(dt) residual; without, f/k1 (≈ 0.3 to 1.8 rad).
    assert np.max(np.abs(err[late])) < 1e-3
    np.testing.assert_allclose(
        bare[late], -(5 + 2 * ts_bare[late]) / 16 + 2 * 16 / 16**2, rtol=1e-2
    )


def test_attitude_error_dynamics_are_the_designed_poles():
    """Initial error, no disturbance: e(t) → (a2 e^{−a1 t} − a1 e^{−a2 t})/(a2 − a1)·e0,
    the response of s² + k2 s + k1 = (s + a1)(s + a2) (eq. 16, 19), at first order in dt."""
    a1, a2, e0 = 2.0, 8.0, 0.3
    k1, k2 = a1 * a2, a1 + a2

    def deviation(dt):
        ts, err = run_angle_loop(
            True, lambda t: np.zeros(1), y0=-e0, t_end=3.0, k1=k1, k2=k2, dt=dt, slope=0.0
        )
        analytic = (a2 * np.exp(-a1 * ts) - a1 * np.exp(-a2 * ts)) / (a2 - a1) * e0
        return np.max(np.abs(err - analytic))

    d1, d2 = deviation(2e-3), deviation(1e-3)
    assert d1 / d2 == pytest.approx(2.0, rel=0.1)
    assert d2 < 0.01 * e0


def test_attitude_controller_holds_against_constant_torque_and_wraps_yaw():
    inertia = np.array([0.02145, 0.02145, 0.03223])
    controller = AttitudeMCPCC(AttitudeMCPCCConfig(), inertia, 2e-3)
    torque = np.array([0.05, -0.03, 0.02])  # N·m, e.g. an offset payload
    plant = SecondOrderPlant(
        1 / inertia, lambda t: torque / inertia, np.array([0.0, 0.0, math.pi - 0.05]), np.zeros(3)
    )
    controller.reset(plant.position, plant.rate)
    command = np.array([0.1, -0.05, -math.pi + 0.05])  # yaw across ±π: +0.1 rad, not −2π
    for _ in range(int(8.0 / 2e-3)):
        tau = controller.command(2e-3, wrap_angle(plant.position), plant.rate, command)
        controller.advance(2e-3, plant.rate, tau)
        plant.step(2e-3, tau)
        assert abs(plant.position[2] - math.pi) < 0.2  # never takes the long way round
    np.testing.assert_allclose(wrap_angle(plant.position - command), 0.0, atol=1e-4)
    np.testing.assert_allclose(controller.f_hat, torque / inertia, rtol=1e-3)


@pytest.mark.parametrize("name", ["cfo-mcpcc", "ieso-mcpcc", "ladrc", "nladrc", "nlmpc", "px4-pid"])
def test_command_then_settle_is_the_step_and_the_observer_advances_in_settle(name):
    """The runtime sends ``command``'s setpoint before ``settle`` advances the observer:
    outputs and states after must be ``step``'s, tick for tick; a controller with an
    observer that is never settled drifts from them (its advance is in ``settle``)."""
    from groundctl.control.registry import CONTROLLERS, make_config, make_controller
    from groundctl.control.rotations import quat_from_euler
    from groundctl.control.types import KnownModel, Reference, VehicleState

    model = KnownModel(mass=2.125, max_thrust=46.3)
    config = make_config(name, {"offset_free": True} if name == "nlmpc" else None)
    dt = 1.0 / CONTROLLERS[name].rate_hz
    whole, split, unsettled = (make_controller(name, model, dt, config) for _ in range(3))
    rng = np.random.default_rng(3)
    drifted = False
    for n in range(200):
        state = VehicleState(rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.2,
                             quat_from_euler(*rng.normal(size=3) * 0.05),
                             quat_from_euler(*rng.normal(size=3) * 0.05))  # fmt: skip
        reference = Reference(np.array([0.3, -0.2, -1.0]), np.array([0.1, 0.0, 0.0]))
        expected = whole.step(dt, state, reference)
        got = split.command(dt, state, reference)
        split.settle()
        assert got.setpoint == expected.setpoint, n
        for a, b in zip(
            vars(got.internals).values(), vars(expected.internals).values(), strict=True
        ):
            np.testing.assert_array_equal(a, b)
        drifted |= unsettled.command(dt, state, reference).setpoint != expected.setpoint
    assert drifted == CONTROLLERS[name].observer
