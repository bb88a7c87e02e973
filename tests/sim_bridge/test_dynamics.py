"""Rigid-body and rotor physics against analytic results (DESIGN 5.1)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from groundctl.control.types import G
from labspec.vehicle import PRESETS
from sim_bridge.disturbances.payloads import RigidPayload, airframe
from sim_bridge.dynamics import quadrotor as body
from sim_bridge.sim import Setpoint, Simulation, SimulationConfig, hover_setpoint

STANDARD = PRESETS["standard"]
STILL_AIR = np.zeros(3)


def start_state(position=(0.0, 0.0, -100.0), rotor_speed=0.0, rates=(0.0, 0.0, 0.0)):
    x = np.zeros(body.STATE_SIZE)
    x[body.POS : body.POS + 3] = position
    x[body.QUAT] = 1.0
    x[body.RATE : body.RATE + 3] = rates
    x[body.ROTOR : body.ROTOR + 4] = rotor_speed
    return x


def integrate(x, af, throttle, dt, steps, wind=STILL_AIR, landed=False):
    work = np.zeros((5, body.STATE_SIZE))
    throttle = np.asarray(throttle, dtype=np.float64)
    impacts = []
    for _ in range(steps):
        landed, impact, _ = body.rk4_step(x, throttle, wind, af, dt, landed, work)
        impacts.append(impact)
    return landed, max(impacts)


def test_hover_thrust_holds_altitude_through_the_inner_loop():
    sim = Simulation(SimulationConfig(airborne=True, initial_position=(0.0, 0.0, -2.0)))
    log = sim.hold(20.0, hover_setpoint(STANDARD))
    assert np.max(np.abs(log.position - [0.0, 0.0, -2.0])) < 1e-9
    assert np.max(np.abs(log.throttle - STANDARD.hover_throttle)) < 1e-9


def test_free_fall_accelerates_at_g():
    af = airframe(replace(STANDARD, body_drag=(0.0, 0.0, 0.0)))
    x = start_state()
    integrate(x, af, np.zeros(4), 1e-3, 3000)
    t = 3.0
    assert x[body.POS + 2] == pytest.approx(-100.0 + 0.5 * G * t**2, abs=1e-9)
    assert x[body.VEL + 2] == pytest.approx(G * t, abs=1e-9)


def test_torque_free_spin_conserves_angular_momentum_and_energy():
    # An asymmetric body (a rigid payload off every axis) tumbling with motors off.
    vehicle = replace(STANDARD, body_drag=(0.0, 0.0, 0.0), rotor_inertia=0.0)
    af = airframe(vehicle, rigid=(RigidPayload(0.3, (0.1, -0.05, 0.04)),), translation_locked=True)
    x = start_state(rates=(3.0, 0.4, 2.0))

    def invariants():
        rot = body._rotation(x[body.QUAT : body.QUAT + 4])
        w = x[body.RATE : body.RATE + 3]
        return rot @ (af.inertia @ w), 0.5 * w @ af.inertia @ w

    momentum0, energy0 = invariants()
    integrate(x, af, np.zeros(4), 1e-3, 10000)
    momentum, energy = invariants()
    assert np.linalg.norm(x[body.RATE : body.RATE + 3] - [3.0, 0.4, 2.0]) > 0.1  # it tumbles
    np.testing.assert_allclose(momentum, momentum0, rtol=1e-8, atol=1e-10)
    assert energy == pytest.approx(energy0, rel=1e-8)


@pytest.mark.parametrize(("start", "target", "tau_name"), [(0.25, 1.0, "up"), (1.0, 0.25, "down")])
def test_motor_step_response_has_the_configured_time_constant(start, target, tau_name):
    af = airframe(STANDARD, translation_locked=True)
    omega_max = STANDARD.max_rotor_speed
    x = start_state(rotor_speed=omega_max * math.sqrt(start))
    tau = getattr(STANDARD, f"motor_time_constant_{tau_name}")
    w0, w1 = omega_max * math.sqrt(start), omega_max * math.sqrt(target)
    dt = 1e-4
    for k in range(1, 6):
        integrate(x, af, np.full(4, target), dt, round(tau / 5 / dt))
        expected = w1 + (w0 - w1) * math.exp(-k / 5)
        np.testing.assert_allclose(x[body.ROTOR : body.ROTOR + 4], expected, rtol=1e-9)


def test_dropped_vehicle_lands_without_bouncing():
    af = airframe(replace(STANDARD, body_drag=(0.0, 0.0, 0.0)))
    x = start_state(position=(0.3, -0.2, -1.0))
    landed, impact = integrate(x, af, np.zeros(4), 1e-3, 500)
    assert landed
    assert impact == pytest.approx(math.sqrt(2 * G * 1.0), rel=0.01)
    z = []
    for _ in range(1000):
        landed, _ = integrate(x, af, np.zeros(4), 1e-3, 1, landed=landed)
        z.append(x[body.POS + 2])
    assert landed and max(z) == 0.0 and min(z) == 0.0  # on the floor, not in it, not above
    np.testing.assert_array_equal(x[body.VEL : body.VEL + 3], 0.0)
    np.testing.assert_allclose(x[body.POS : body.POS + 2], [0.3, -0.2])


def test_landed_vehicle_takes_off_only_when_thrust_exceeds_weight():
    sim = Simulation(SimulationConfig(vehicle=replace(STANDARD, body_drag=(0.0, 0.0, 0.0))))
    log = sim.hold(2.0, Setpoint.from_euler(0.0, 0.0, 0.0, 0.9 * STANDARD.hover_throttle))
    assert log.landed.all() and np.all(log.position[:, 2] == 0.0)
    log = sim.hold(1.0, Setpoint.from_euler(0.0, 0.0, 0.0, 1.2 * STANDARD.hover_throttle))
    assert not log.landed[-1] and log.position[-1, 2] < -0.3
    # a = (1.2 − 1) g once the rotors have spun up: z ≈ −½ a t² over the last 0.5 s
    late = log.t > 2.5
    accel = np.gradient(np.gradient(log.position[late, 2], log.t[late]), log.t[late])
    assert np.median(accel) == pytest.approx(-0.2 * G, rel=0.02)
