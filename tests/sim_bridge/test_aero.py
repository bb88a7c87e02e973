"""Drag on the air-relative velocity: terminal velocities and the steady tilt in wind."""

import math
from dataclasses import replace

import numpy as np
import pytest

from groundctl.control.registry import make_config, make_controller
from groundctl.control.types import G, Reference
from labspec.vehicle import PRESETS
from sim_bridge.disturbances.payloads import airframe
from sim_bridge.disturbances.wind import ConstantWind
from sim_bridge.dynamics import quadrotor as body
from sim_bridge.lockstep import fly_reference
from sim_bridge.sim import Simulation, SimulationConfig

STANDARD = PRESETS["standard"]

# The paper's outer gains (k_v = 6, ω = 3) need an attitude loop faster than the
# paper's own inner loop in this model (see the closing note of issue 3); a steady
# state does not depend on them, so hold position with slower ones.
STEADY_HOLD = {"k_v": [2.0, 2.0, 2.0], "observer_omega": [1.0, 1.0, 1.0]}


def test_falling_body_in_wind_reaches_the_analytic_terminal_velocity():
    c = (0.03, 0.03, 0.06)
    vehicle = replace(STANDARD, body_drag=c)
    af = airframe(vehicle)
    x = np.zeros(body.STATE_SIZE)
    x[body.QUAT], x[body.POS + 2] = 1.0, -5000.0
    wind = np.array([3.0, -2.0, 0.0])
    work = np.zeros((5, body.STATE_SIZE))
    for _ in range(80000):
        body.rk4_step(x, np.zeros(4), wind, af, 1e-3, False, work)
    v = x[body.VEL : body.VEL + 3]
    # Horizontally the air carries it along; vertically c_z |v_a| v_z = m g with v_a ≈ (0, 0, v_z).
    np.testing.assert_allclose(v[:2], wind[:2], atol=1e-6)
    assert v[2] == pytest.approx(math.sqrt(vehicle.mass * G / c[2]), rel=1e-6)


def steady_tilt(vehicle, wind_speed):
    """Pitch and rotor speed at which thrust, rotor H-forces, body drag and weight
    balance for a vehicle at rest in a wind along +x (solved by Newton's method)."""
    k, kf, m = vehicle.rotor_drag_coefficient, vehicle.thrust_coefficient, vehicle.mass
    c = vehicle.body_drag[0]
    assert vehicle.body_drag[0] == vehicle.body_drag[2]  # isotropic drag keeps this planar

    def residual(v):
        theta, omega = v
        thrust = 4 * kf * omega**2
        h = 4 * k * omega * wind_speed * math.cos(theta)
        return np.array(
            [
                -thrust * math.sin(theta) + h * math.cos(theta) + c * wind_speed**2,
                -thrust * math.cos(theta) - h * math.sin(theta) + m * G,
            ]
        )

    v = np.array([0.0, vehicle.max_rotor_speed * math.sqrt(vehicle.hover_throttle)])
    for _ in range(50):
        jac = np.column_stack(
            [(residual(v + d) - residual(v - d)) / 2e-7 for d in np.eye(2) * 1e-7]
        )
        v = v - np.linalg.solve(jac, residual(v))
    return v


@pytest.mark.parametrize("rotor_drag", [0.0, 8.06428e-5])
def test_constant_wind_gives_the_analytic_steady_tilt(rotor_drag):
    vehicle = replace(STANDARD, body_drag=(0.05, 0.05, 0.05), rotor_drag_coefficient=rotor_drag)
    speed = 5.0
    sim = Simulation(
        SimulationConfig(
            vehicle=vehicle,
            airborne=True,
            initial_position=(0.0, 0.0, -1.5),
            wind=(ConstantWind((speed, 0.0, 0.0)),),
        )
    )
    controller = make_controller(
        "cfo-mcpcc", vehicle.known_model(), config=make_config("cfo-mcpcc", STEADY_HOLD)
    )
    hold = np.array([0.0, 0.0, -1.5])
    log = fly_reference(sim, controller, lambda t: Reference(hold.copy()), 25.0).mission_log
    tail = log.t > 20.0
    theta, omega = steady_tilt(vehicle, speed)
    assert np.abs(log.velocity[tail]).max() < 1e-3
    assert np.mean(log.euler[tail, 1]) == pytest.approx(theta, abs=math.radians(0.02))
    assert np.mean(log.rotor_speed[tail]) == pytest.approx(omega, rel=1e-3)
    if rotor_drag == 0.0:
        # nose up into the wind: tan θ = c V² / (m g)
        assert theta == pytest.approx(math.atan(0.05 * speed**2 / (vehicle.mass * G)), rel=1e-9)
    else:
        assert theta > math.atan(0.05 * speed**2 / (vehicle.mass * G)) + math.radians(1)
