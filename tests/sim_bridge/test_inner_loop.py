"""The vehicle's inner loop and mixer (DESIGN 3.3, 5.3)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from groundctl.control.attitude import AttitudeMCPCC, AttitudeMCPCCConfig
from groundctl.control.types import ConfigError, G
from labspec.vehicle import PRESETS, ROTOR_DIRECTIONS, ROTOR_SPIN
from sim_bridge.disturbances.payloads import SlungPayload, midpoint_of_motors_1_4
from sim_bridge.inner.attitude import PAPER_HORIZONTAL_RATIO, InnerLoopConfig, PX4AttitudeGains
from sim_bridge.inner.mixer import (
    MIX_SIGNS,
    ROLL_PITCH_LIMITED,
    THRUST_LIMITED,
    YAW_LIMITED,
    mix_compiled,
)
from sim_bridge.sim import Setpoint, Simulation, SimulationConfig

STANDARD = PRESETS["standard"]
EXACT = np.array(STANDARD.exact_power_coefficients())


def produced(throttle, vehicle=STANDARD):
    """Total thrust and body torques the rotors make at these throttles (thrust-linear)."""
    thrust = throttle * vehicle.motor_max_thrust
    xy = ROTOR_DIRECTIONS * vehicle.arm_length
    return np.array(
        [
            thrust.sum(),
            -(xy[:, 1] * thrust).sum(),
            (xy[:, 0] * thrust).sum(),
            -(ROTOR_SPIN * vehicle.yaw_moment_ratio * thrust).sum(),
        ]
    )


def run_mixer(channels, power=EXACT):
    throttle, applied = np.zeros(4), np.zeros(4)
    flags = mix_compiled(np.asarray(channels, float), power, MIX_SIGNS, throttle, applied)
    return throttle, applied, flags


def test_mixer_with_exact_coefficients_produces_the_commanded_thrust_and_torques():
    rng = np.random.default_rng(0)
    for _ in range(50):
        channels = [rng.uniform(12, 24), *rng.uniform(-0.6, 0.6, 2), rng.uniform(-0.05, 0.05)]
        throttle, applied, flags = run_mixer(channels)
        assert flags == 0
        np.testing.assert_allclose(applied, channels, rtol=1e-12)
        np.testing.assert_allclose(produced(throttle), channels, rtol=1e-9, atol=1e-12)


def test_mixer_keeps_attitude_authority_first_and_reports_saturation():
    # Near full thrust a roll command fits only by lowering the collective.
    throttle, applied, flags = run_mixer([36.0, 1.5, 0.0, 0.0])
    assert flags == THRUST_LIMITED
    assert applied[1] == pytest.approx(1.5) and applied[0] < 36.0
    assert throttle.max() == pytest.approx(1.0)
    np.testing.assert_allclose(produced(throttle), applied, rtol=1e-9, atol=1e-12)
    # Yaw gives way before roll and pitch.
    throttle, applied, flags = run_mixer([20.0, 2.0, 0.0, 0.5])
    assert flags & YAW_LIMITED and not flags & ROLL_PITCH_LIMITED
    assert applied[1] == pytest.approx(2.0) and 0.0 <= applied[3] < 0.5
    np.testing.assert_allclose(produced(throttle), applied, rtol=1e-9, atol=1e-12)
    # More roll than the motors can make is scaled down, never inverted.
    throttle, applied, flags = run_mixer([20.0, 9.0, 0.0, 0.0])
    assert flags & ROLL_PITCH_LIMITED and 0.0 < applied[1] < 9.0
    assert throttle.min() >= 0.0 and throttle.max() <= 1.0
    np.testing.assert_allclose(produced(throttle), applied, rtol=1e-9, atol=1e-12)


def test_paper_power_coefficients_by_method():
    cfo = InnerLoopConfig(kind="cfo").power_coefficients(STANDARD)
    ieso = InnerLoopConfig(kind="ieso").power_coefficients(STANDARD)
    np.testing.assert_allclose(cfo, [0.026, 0.163, 0.163, 1.229], rtol=5e-3)
    np.testing.assert_allclose(ieso, [0.026, 0.456, 0.456, 1.229], rtol=5e-3)
    assert ieso[1] / cfo[1] == pytest.approx(PAPER_HORIZONTAL_RATIO)
    with pytest.raises(ConfigError, match="power coefficients must be 4 numbers"):
        InnerLoopConfig(power=(0.026, 0.1, 0.1))


def analytic_step(t_end, amplitude, k1, k2, c, dt_control=0.002, dt=1e-5):
    """Eq. (40) on the ideal plant ÿ = u with HOD3 (poles (s + c)³) on a step command:
    poles (s + c)³ (s² + k2 s + k1). The controller runs at ``dt_control`` with forward
    Euler and holds ``u`` in between, as the vehicle does; the plant is integrated finely.
    Written out here, independently of the library."""
    h1, h2, h3 = 3 * c, 3 * c * c, c**3
    z1 = z2 = z3 = y = rate = 0.0
    out = []
    per = round(dt_control / dt)
    for _ in range(round(t_end / dt_control)):
        out.append(y)
        e = amplitude - z1
        ref_rate, ref_accel = z2 + h1 * e, z3 + h2 * e
        u = k1 * (z1 - y) + k2 * (ref_rate - rate) + ref_accel
        z1, z2, z3 = (
            z1 + dt_control * ref_rate,
            z2 + dt_control * ref_accel,
            z3 + dt_control * h3 * e,
        )
        for _ in range(per):
            y, rate = y + dt * rate + 0.5 * dt * dt * u, rate + dt * u
    return np.array(out)


def settling_time(t, y, target, band=0.02):
    outside = np.nonzero(np.abs(y - target) > band * abs(target))[0]
    return t[outside[-1] + 1]


PAPER_POLES = (8 - 4 * math.sqrt(3), 8 + 4 * math.sqrt(3))  # k1 = k2 = 16


IDEAL_ACTUATORS = replace(
    STANDARD, motor_time_constant_up=0.001, motor_time_constant_down=0.001, rotor_inertia=0.0
)


@pytest.mark.parametrize(
    ("a1", "a2", "vehicle", "tolerance_deg", "overshoot_rel"),
    [
        # 1 ms massless rotors: the loop is what its poles and discretisation say
        (6.0, 12.0, IDEAL_ACTUATORS, 0.2, 0.02),
        (*PAPER_POLES, IDEAL_ACTUATORS, 0.2, 0.02),
        # x500 motors (12.5/25 ms) lag the first 0.1 s
        (*PAPER_POLES, STANDARD, 2.5, 0.35),
    ],
)
def test_attitude_step_settles_as_the_poles_predict(a1, a2, vehicle, tolerance_deg, overshoot_rel):
    # without the rotors' edgewise-flow moment, which turns the sideways drift the roll
    # starts into a pitch moment (tests/sim_bridge/test_stand.py covers it)
    sim = Simulation(
        SimulationConfig(
            vehicle=replace(vehicle, rolling_moment_coefficient=0.0),
            airborne=True,
            initial_position=(0.0, 0.0, -30.0),
            inner=InnerLoopConfig(mcpcc=AttitudeMCPCCConfig.from_poles(a1, a2)),
        )
    )
    step = math.radians(10.0)
    log = sim.hold(2.5, Setpoint.from_euler(step, 0.0, 0.0, STANDARD.hover_throttle))
    expected = analytic_step(2.5, step, a1 * a2, a1 + a2, 10.0)
    roll = log.euler[:, 0]
    assert np.abs(roll - expected).max() < math.radians(tolerance_deg)
    # HOD3's numerator gives the step an overshoot (≈ 45 % here) the poles alone do not show
    assert roll.max() - step == pytest.approx(expected.max() - step, rel=overshoot_rel)
    if vehicle is IDEAL_ACTUATORS:
        t_sim, t_ana = settling_time(log.t, roll, step), settling_time(log.t, expected, step)
        assert t_sim == pytest.approx(t_ana, abs=0.02)
    assert np.abs(roll[log.t > 2.0] - step).max() < 0.03 * step
    assert np.abs(log.euler[:, 1:]).max() < 1e-6  # no coupling into pitch and yaw


def test_sim_inner_loop_runs_the_control_librarys_equations():
    """The compiled inner loop and :class:`AttitudeMCPCC` agree step by step."""
    sim = Simulation(SimulationConfig(airborne=True, initial_position=(0.0, 0.0, -30.0)))
    commands = [(0.03, -0.02, 0.005), (-0.01, 0.02, -0.003), (0.0, 0.0, 0.0)]
    for roll, pitch, yaw in commands:
        sim.hold(0.3, Setpoint.from_euler(roll, pitch, yaw, STANDARD.hover_throttle))
    log = sim.log()
    assert not np.any(log.saturation)
    reference = AttitudeMCPCC(AttitudeMCPCCConfig(), np.array(STANDARD.inertia), 0.002)
    reference.reset(log.euler[0], np.zeros(3))
    for k in range(len(log.t)):
        roll, pitch, _ = log.euler[k]
        p, q, r = log.rates[k]
        euler_rate = np.array(
            [
                p + (q * math.sin(roll) + r * math.cos(roll)) * math.tan(pitch),
                q * math.cos(roll) - r * math.sin(roll),
                (q * math.sin(roll) + r * math.cos(roll)) / math.cos(pitch),
            ]
        )
        command = np.array(commands[min(k // 150, 2)])
        torque = reference.command(0.002, log.euler[k], euler_rate, command)
        np.testing.assert_allclose(torque, log.torque[k], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(reference.f_hat, log.f_hat_attitude[k], rtol=1e-9, atol=1e-12)
        reference.advance(0.002, euler_rate, log.torque[k])


def fly_side_payload(kind, compensate=True):
    """The paper's roll experiment on a stand: 0.2 kg on a 0.4 m wire hung from the
    midpoint of motors 1 and 4, a ±10° roll sine at 0.2 Hz sent at 100 Hz."""
    payload = SlungPayload(0.2, 0.4, attach=midpoint_of_motors_1_4(STANDARD))
    sim = Simulation(
        SimulationConfig(
            airborne=True,
            initial_position=(0.0, 0.0, -1.5),
            translation_locked=True,
            inner=InnerLoopConfig(kind=kind, compensate=compensate),
            payloads=(("side", payload),),
        )
    )
    thrust = (STANDARD.mass + 0.2) * G / STANDARD.max_thrust
    commands = []
    for k in range(1000):
        roll = math.radians(10.0) * math.sin(2 * math.pi * 0.2 * k * 0.01)
        sim.send(Setpoint.from_euler(roll, 0.0, 0.0, thrust))
        sim.advance(0.01)
        commands += [roll] * 5
    log = sim.log()
    error = np.degrees(np.abs(log.euler[:, 0] - np.array(commands)))
    return log, float(np.mean(error[log.t > 2.0]))


def test_side_payload_cfo_holds_roll_far_better_than_without_f_hat():
    cfo_log, cfo = fly_side_payload("cfo")
    _, bare = fly_side_payload("cfo", compensate=False)
    _, ieso = fly_side_payload("ieso")
    assert cfo < 0.2  # degrees; the paper reports 0.64 for CFO-MCPCC
    assert bare > 50 * cfo
    assert ieso > cfo  # the paper: 6.1 for IESO-MCPCC
    # and f̂ tracks the true lumped roll disturbance (≈ 14 rad/s² from the wire's torque)
    late = cfo_log.t > 2.0
    truth, estimate = cfo_log.f_true_attitude[late, 0], cfo_log.f_hat_attitude[late, 0]
    rms = math.sqrt(np.mean(truth**2))
    assert rms > 10.0
    assert math.sqrt(np.mean((estimate - truth) ** 2)) < 0.05 * rms


def test_px4_attitude_and_rate_pid_tracks_a_step_without_overshoot():
    sim = Simulation(
        SimulationConfig(
            airborne=True, initial_position=(0.0, 0.0, -30.0), inner=InnerLoopConfig(kind="px4")
        )
    )
    step = math.radians(10.0)
    log = sim.hold(2.0, Setpoint.from_euler(0.0, step, 0.0, STANDARD.hover_throttle))
    pitch = log.euler[:, 1]
    assert pitch.max() < 1.05 * step
    assert log.t[np.argmax(pitch > 0.9 * step)] < 0.6
    assert pitch[-1] == pytest.approx(step, rel=0.01)
    assert np.all(np.isnan(log.f_hat_attitude))  # no observer in the PID loop


def test_inner_loop_rate_must_keep_the_observer_euler_stable():
    config = InnerLoopConfig(rate_hz=100.0, mcpcc=AttitudeMCPCCConfig(observer_omega=(60.0,) * 3))
    with pytest.raises(ConfigError, match=r"CFO3 .*forward Euler is unstable"):
        Simulation(SimulationConfig(inner=config))
    with pytest.raises(ConfigError, match="multiple of the inner loop rate"):
        SimulationConfig(physics_hz=1000.0, inner=InnerLoopConfig(rate_hz=300.0))
    with pytest.raises(ConfigError, match="inner loop must be one of"):
        InnerLoopConfig(kind="lqr")
    with pytest.raises(ConfigError, match=r"rate_p must be finite and >= 0 \(roll, pitch, yaw\)"):
        PX4AttitudeGains(rate_p=(0.15, -0.15, 0.2))
    with pytest.raises(ConfigError, match="attitude_p must be finite"):
        PX4AttitudeGains(attitude_p=(4.0, 4.0))
