"""Desired-angle extraction (eq. 3–4) and the output clamps."""

import math

import numpy as np
import pytest

from groundctl.control.rotations import quat_from_euler, rotation_from_quat
from groundctl.control.thrust import (
    attitude_from_body_z,
    body_z_horizontal,
    limit_tilt,
    observer_input,
    realised_virtual_control,
    setpoint_from_virtual_control,
)
from groundctl.control.types import ConfigError, KnownModel, OutputLimits, VehicleState

MODEL = KnownModel(mass=2.125, max_thrust=46.3)
RNG = np.random.default_rng(42)


def test_round_trip_for_random_feasible_inputs():
    for _ in range(2000):
        tilt = RNG.uniform(0, math.radians(80))
        heading = RNG.uniform(-math.pi, math.pi)
        ux, uy = math.sin(tilt) * math.cos(heading), math.sin(tilt) * math.sin(heading)
        yaw = RNG.uniform(-math.pi, math.pi)
        roll, pitch = attitude_from_body_z(ux, uy, yaw)
        np.testing.assert_allclose(body_z_horizontal(roll, pitch, yaw), [ux, uy], atol=1e-12)
        # …and it is the body z axis of the ZYX attitude (not only eq. 3's algebra).
        body_z = rotation_from_quat(quat_from_euler(roll, pitch, yaw))[:, 2]
        np.testing.assert_allclose(body_z[:2], [ux, uy], atol=1e-12)
        assert math.cos(roll) * math.cos(pitch) == pytest.approx(math.cos(tilt), abs=1e-12)


def test_paper_eq4_without_the_cos_phi_is_wrong_at_large_roll():
    """The paper drops 1/cos φ_d from θ_d; at 30° roll and 30° pitch that matters."""
    ux, uy = body_z_horizontal(math.radians(30), math.radians(30), 0.0)
    roll, pitch = attitude_from_body_z(float(ux), float(uy), 0.0)
    assert math.degrees(pitch) == pytest.approx(30.0, abs=1e-9)
    assert math.degrees(math.asin(ux)) == pytest.approx(25.66, abs=0.01)


@pytest.mark.parametrize("max_tilt_deg", [20.0, 35.0, 45.0])
def test_tilt_clamp_engages_exactly_at_the_limit(max_tilt_deg):
    max_tilt = math.radians(max_tilt_deg)
    direction = np.array([0.6, -0.8])
    below, limited = limit_tilt(direction * math.sin(max_tilt) * (1 - 1e-12), max_tilt)
    assert not limited
    above, limited = limit_tilt(direction * math.sin(max_tilt) * (1 + 1e-12), max_tilt)
    assert limited
    np.testing.assert_allclose(above / np.linalg.norm(above), direction)
    limits = OutputLimits(max_tilt=max_tilt)
    setpoint, applied = setpoint_from_virtual_control(
        np.array([3.0, -4.0, 20.0]), 0.7, MODEL, limits
    )
    assert setpoint.tilt_limited
    tilt = math.acos(math.cos(setpoint.roll) * math.cos(setpoint.pitch))
    assert tilt == pytest.approx(max_tilt, abs=1e-12)
    np.testing.assert_allclose(applied[:2], direction * math.sin(max_tilt), atol=1e-12)


def test_thrust_is_normalised_with_the_known_tilt_model():
    limits = OutputLimits()
    hover = MODEL.mass * MODEL.gravity
    level, applied = setpoint_from_virtual_control(np.array([0.0, 0.0, hover]), 0.0, MODEL, limits)
    assert level.thrust == pytest.approx(MODEL.hover_thrust)
    assert not (level.tilt_limited or level.thrust_limited)
    ux, uy = 0.3, 0.2
    tilted, applied = setpoint_from_virtual_control(np.array([ux, uy, hover]), 0.3, MODEL, limits)
    cos_tilt = math.cos(tilted.roll) * math.cos(tilted.pitch)
    assert tilted.thrust * MODEL.max_thrust * cos_tilt == pytest.approx(hover)
    np.testing.assert_allclose(applied, [ux, uy, hover])


def test_thrust_clamps_engage_exactly_at_the_limits():
    limits = OutputLimits(thrust_min=0.25, thrust_max=0.875)
    model = KnownModel(mass=2.125, max_thrust=64.0)  # so that U / T_max is exact in binary
    for target, limited in (
        (0.25, False),
        (0.875, False),
        (0.25 - 1e-9, True),
        (0.875 + 1e-9, True),
    ):
        u = np.array([0.0, 0.0, target * model.max_thrust])
        setpoint, applied = setpoint_from_virtual_control(u, 0.0, model, limits)
        assert setpoint.thrust_limited is limited
        assert setpoint.thrust == min(max(target, 0.25), 0.875)
        assert applied[2] == setpoint.thrust * model.max_thrust


def test_infeasible_horizontal_demand_is_limited_not_nan():
    setpoint, _ = setpoint_from_virtual_control(
        np.array([5.0, 5.0, 10.0]), 0.0, MODEL, OutputLimits()
    )
    assert setpoint.tilt_limited and math.isfinite(setpoint.roll) and math.isfinite(setpoint.pitch)


def test_the_realised_input_is_eq_3_on_the_measured_attitude():
    """u_x, u_y: the measured body z's horizontal part; U: the commanded thrust (N)
    times the measured cos φ cos θ — the virtual control the vehicle really applies."""
    for _ in range(200):
        roll, pitch, yaw = RNG.uniform(-0.6, 0.6, 3)
        thrust = RNG.uniform(0.2, 0.9)
        u = realised_virtual_control(MODEL, thrust, quat_from_euler(roll, pitch, yaw))
        np.testing.assert_allclose(u[:2], body_z_horizontal(roll, pitch, yaw), atol=1e-12)
        expected_u = thrust * MODEL.max_thrust * math.cos(roll) * math.cos(pitch)
        assert u[2] == pytest.approx(expected_u, rel=1e-12)


def test_the_observer_is_told_the_realised_or_the_commanded_input():
    setpoint, applied = setpoint_from_virtual_control(
        np.array([0.1, -0.05, 20.0]), 0.3, MODEL, OutputLimits()
    )
    lagging = quat_from_euler(0.02, -0.01, 0.3)  # the attitude loop has not got there yet
    commanded = observer_input("commanded", MODEL, setpoint, applied, lagging)
    realised = observer_input("realised", MODEL, setpoint, applied, lagging)
    np.testing.assert_allclose(commanded, MODEL.input_gain * applied)
    np.testing.assert_allclose(
        realised, MODEL.input_gain * realised_virtual_control(MODEL, setpoint.thrust, lagging)
    )
    assert not np.allclose(commanded, realised)
    with pytest.raises(ConfigError, match="observer_input"):
        from groundctl.control.registry import make_config

        make_config("cfo-mcpcc", {"observer_input": "measured"})


def test_the_autopilots_own_attitude_is_the_one_regulated():
    mocap, own = quat_from_euler(0.01, 0.0, 0.0), quat_from_euler(0.03, 0.0, 0.0)
    assert np.array_equal(VehicleState(np.zeros(3), np.zeros(3), mocap).regulated_attitude, mocap)
    state = VehicleState(np.zeros(3), np.zeros(3), mocap, own)
    assert np.array_equal(state.regulated_attitude, own)
