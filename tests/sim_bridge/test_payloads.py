"""Payloads: offset masses move CoG and inertia; a slung load is a pendulum on a cable
that only pulls; attach and release change the forces at their time."""

import math
from dataclasses import replace

import numpy as np
import pytest

from groundctl.control.types import G
from labspec.vehicle import PRESETS
from sim_bridge.disturbances.payloads import (
    RigidPayload,
    SlungPayload,
    airframe,
    midpoint_of_motors_1_4,
)
from sim_bridge.sim import (
    AttachPayload,
    ReleasePayload,
    Setpoint,
    Simulation,
    SimulationConfig,
)

STANDARD = PRESETS["standard"]
NO_DRAG = replace(STANDARD, body_drag=(0.0, 0.0, 0.0))


def test_rigid_payload_moves_cog_and_inertia_by_the_parallel_axis_theorem():
    side = midpoint_of_motors_1_4(STANDARD)
    assert side == pytest.approx((0.0, 0.225 / math.sqrt(2), 0.0))
    af = airframe(STANDARD, rigid=(RigidPayload(0.2, side),))
    total = 2.325
    cy = 0.2 * side[1] / total
    assert af.mass == pytest.approx(total)
    np.testing.assert_allclose(af.cog, [0.0, cy, 0.0], atol=1e-15)
    ixx = 0.02145 + 2.125 * cy**2 + 0.2 * (side[1] - cy) ** 2
    np.testing.assert_allclose(np.diag(af.inertia), [ixx, 0.02145, 0.03223 + (ixx - 0.02145)])
    np.testing.assert_allclose(af.inertia @ af.inertia_inv, np.eye(3), atol=1e-12)


def test_slung_load_swings_with_the_pendulum_period():
    length = 0.5
    sim = Simulation(
        SimulationConfig(
            airborne=True,
            initial_position=(0.0, 0.0, -3.0),
            translation_locked=True,
            payloads=(("load", SlungPayload(0.5, length)),),
        )
    )
    swing = math.radians(3.0)
    sim.set_load(np.array([length * math.sin(swing), 0.0, -3.0 + length * math.cos(swing)]))
    log = sim.hold(10.0, Setpoint.from_euler(0.0, 0.0, 0.0, 0.6))
    offset = log.load_position[:, 0] - log.position[:, 0]
    crossings = log.t[1:][(offset[:-1] > 0) & (offset[1:] <= 0)]
    period = np.mean(np.diff(crossings))
    assert period == pytest.approx(2 * math.pi * math.sqrt(length / G), rel=2e-3)
    assert np.mean(log.cable_tension) == pytest.approx(0.5 * G, rel=5e-3)


def test_cable_never_pushes_and_never_stretches():
    length = 0.15
    sim = Simulation(
        SimulationConfig(
            vehicle=NO_DRAG,
            airborne=True,
            initial_position=(0.0, 0.0, -60.0),
            payloads=(("load", SlungPayload(0.5, length)),),
        )
    )
    sim.set_load(np.array([0.05, 0.0, -60.0 + 0.05]))  # slack: it falls until the cable snaps taut
    for thrust in (0.6, 0.0, 1.0, 0.05, 0.9, 0.2):
        sim.send(Setpoint.from_euler(0.0, 0.0, 0.0, thrust))
        sim.advance(0.4)
    log = sim.log()
    distance = np.linalg.norm(log.load_position - log.position, axis=1)
    assert log.cable_tension.min() >= 0.0
    assert distance.max() <= length * (1 + 1e-6)
    slack = distance < length * 0.99
    assert slack.any() and np.all(log.cable_tension[slack] == 0.0)
    assert log.cable_tension.max() > 1.4 * 0.5 * G  # full thrust lifts it at > 0.4 g


def vertical_accel(log, t0, t1):
    window = (log.t >= t0) & (log.t < t1)
    fit = np.polyfit(log.t[window], log.velocity[window, 2], 1)
    return fit[0]


def test_release_removes_the_cable_force():
    load = 0.5
    thrust = (NO_DRAG.mass + load) * G / NO_DRAG.max_thrust
    sim = Simulation(
        SimulationConfig(
            vehicle=NO_DRAG,
            airborne=True,
            initial_position=(0.0, 0.0, -30.0),
            payloads=(("load", SlungPayload(load, 0.4)),),
            events=((2.0, ReleasePayload("load")),),
        )
    )
    log = sim.hold(3.0, Setpoint.from_euler(0.0, 0.0, 0.0, thrust))
    assert abs(vertical_accel(log, 1.0, 2.0)) < 1e-3
    assert vertical_accel(log, 2.05, 3.0) == pytest.approx(-load * G / NO_DRAG.mass, rel=1e-3)
    assert np.all(log.cable_tension[log.t >= 2.0] == 0.0)


def test_attaching_a_rigid_payload_midflight_adds_its_weight():
    sim = Simulation(
        SimulationConfig(
            vehicle=NO_DRAG,
            airborne=True,
            initial_position=(0.0, 0.0, -30.0),
            events=((1.0, AttachPayload("box", RigidPayload(0.4, (0.0, 0.0, 0.05)))),),
        )
    )
    log = sim.hold(2.0, Setpoint.from_euler(0.0, 0.0, 0.0, NO_DRAG.hover_throttle))
    assert abs(vertical_accel(log, 0.2, 1.0)) < 1e-6
    expected = G - NO_DRAG.mass * G / (NO_DRAG.mass + 0.4)
    assert vertical_accel(log, 1.0, 2.0) == pytest.approx(expected, rel=1e-3)
