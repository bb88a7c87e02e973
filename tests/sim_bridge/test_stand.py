"""The inner-loop experiments' physics against analytic cases: a stand's pivot below the
CoG (gravity and its inertia about the pivot), rotors above the CoG (the H-force's
moment arm), a slung load released to swing, and a tunnel's turbulence."""

import math
from dataclasses import replace

import numpy as np
import pytest

from groundctl.control.rotations import quat_from_euler, rotation_from_quat
from groundctl.control.types import ConfigError, G
from labspec.vehicle import PRESETS
from sim_bridge.disturbances.payloads import SlungPayload, airframe
from sim_bridge.disturbances.wind import Dryden, WindTunnel
from sim_bridge.dynamics import quadrotor as body
from sim_bridge.sim import Setpoint, Simulation, SimulationConfig

TUNNEL_VEHICLE = PRESETS["wind-tunnel"]
STANDARD = PRESETS["standard"]


def angular_acceleration(af, roll=0.0, rotor_speed=0.0, wind=(0.0, 0.0, 0.0)):
    """ω̇ (body) of a vehicle at rest on its stand at ``roll``, rotors at one speed."""
    x = np.zeros(body.STATE_SIZE)
    x[body.QUAT : body.QUAT + 4] = quat_from_euler(roll, 0.0, 0.0)
    x[body.ROTOR : body.ROTOR + 4] = rotor_speed
    throttle = np.full(4, (rotor_speed / af.omega_max) ** 2)
    out = np.zeros(body.STATE_SIZE)
    rot = rotation_from_quat(x[body.QUAT : body.QUAT + 4])
    body.derivative(x, throttle, np.array(wind, dtype=float), af, rot, out)
    return out[body.RATE : body.RATE + 3]


@pytest.mark.parametrize("roll_deg", [5.0, 20.0, -12.0])
def test_a_pivot_below_the_cog_is_an_inverted_pendulum(roll_deg):
    """CoG d above the pivot: the weight tips it further, ω̇ = m g d sin φ / (I_x + m d²)
    (the inertia about the pivot, parallel-axis)."""
    d, phi = 0.02, math.radians(roll_deg)
    vehicle = replace(TUNNEL_VEHICLE, rotor_drag_coefficient=0.0)
    af = airframe(vehicle, translation_locked=True, pivot=(0.0, 0.0, d))
    m, ix = vehicle.mass, vehicle.inertia[0]
    alpha = angular_acceleration(af, roll=phi)
    assert alpha[0] == pytest.approx(m * G * d * math.sin(phi) / (ix + m * d * d), rel=1e-9)
    assert alpha[1] == pytest.approx(0.0, abs=1e-12)
    assert af.inertia[0, 0] == pytest.approx(ix + m * d * d)


def test_a_stand_that_holds_the_cog_makes_no_gravity_moment():
    af = airframe(TUNNEL_VEHICLE, translation_locked=True)
    np.testing.assert_allclose(angular_acceleration(af, roll=0.3), 0.0, atol=1e-12)


def test_rotors_above_the_cog_pitch_the_vehicle_downwind():
    """Air along +x past a vehicle at rest: each hub's H-force k ω W is downwind, h above
    the pivot at the CoG, so the pitch moment is −4 h k ω W (FRD: nose down, its top
    pushed downwind)."""
    h, wind, omega = 0.02, 6.0, 1500.0
    vehicle = replace(TUNNEL_VEHICLE, rotor_height=h)
    af = airframe(vehicle, translation_locked=True)
    alpha = angular_acceleration(af, rotor_speed=omega, wind=(wind, 0.0, 0.0))
    k = vehicle.rotor_drag_coefficient
    assert alpha[1] == pytest.approx(-4 * h * k * omega * wind / vehicle.inertia[1], rel=1e-9)
    level = airframe(replace(vehicle, rotor_height=0.0), translation_locked=True)
    flat = angular_acceleration(level, rotor_speed=omega, wind=(wind, 0.0, 0.0))
    assert flat[1] == pytest.approx(0.0, abs=1e-9)


def test_a_released_load_swings_from_its_release_angle_at_the_pendulum_period():
    length, release = 0.4, math.radians(15.0)
    load = SlungPayload(0.2, length, release_angle=release)
    config = SimulationConfig(airborne=True, initial_position=(0.0, 0.0, -3.0),
                              translation_locked=True, payloads=(("load", load),))  # fmt: skip
    sim = Simulation(config)
    log = sim.hold(6.0, Setpoint.from_euler(0.0, 0.0, 0.0, 0.6))
    offset = log.load_position - log.position
    angle = np.arctan2(offset[:, 1], offset[:, 2])
    assert angle[0] == pytest.approx(release, abs=1e-3)
    assert np.max(np.abs(angle)) == pytest.approx(release, rel=0.01)
    crossings = log.t[1:][(angle[:-1] > 0) & (angle[1:] <= 0)]
    # the period of a 15° swing: 2π√(L/g) (1 + θ²/16 + …)
    period = 2 * math.pi * math.sqrt(length / G) * (1 + release**2 / 16)
    assert np.mean(np.diff(crossings)) == pytest.approx(period, rel=2e-3)


def test_tunnel_turbulence_has_its_intensity_along_the_flow():
    tunnel = WindTunnel.at_level(4)
    turbulence = tunnel.turbulence(0.05, 0.1, seed=3)
    samples = turbulence.sample(np.arange(0.0, 400.0, 1e-3))
    rms = np.sqrt(np.mean(samples**2, axis=0))
    np.testing.assert_allclose(rms, 0.05 * 6.0, rtol=0.05)
    assert abs(np.mean(samples[:, 0])) < 0.02


def test_stand_settings_that_cannot_be_are_refused():
    with pytest.raises(ConfigError, match="stand_pivot needs translation_locked"):
        SimulationConfig(stand_pivot=(0.0, 0.0, 0.02))
    with pytest.raises(ConfigError, match="given together"):
        Dryden(rms=0.3)
    with pytest.raises(ConfigError, match="within ±90°"):
        SlungPayload(0.2, 0.4, release_angle=math.radians(95.0))
    with pytest.raises(ConfigError, match="intensity must be in"):
        WindTunnel.at_level(2).turbulence(1.5, 0.1)


@pytest.mark.parametrize("spin", [1.0, -1.0])
@pytest.mark.parametrize("axis", [0, 1])
def test_an_edgewise_flow_turns_each_rotor_about_the_flow_whatever_its_spin(spin, axis):
    """The rolling moment of a rotor in edgewise flow, −|ω| μ₁ v_⊥ on the air-relative
    hub velocity (PX4 Gazebo's MulticopterMotorModel): flow W along body x or y past a
    level vehicle at rest gives 4 μ₁ ω W about that axis, pointing downwind, the same for
    either spin direction, so the four add instead of cancelling; axial flow gives none."""
    wind, omega = 6.0, 1500.0
    vehicle = replace(TUNNEL_VEHICLE, rotor_drag_coefficient=0.0, body_drag=(0.0, 0.0, 0.0))
    af = airframe(vehicle, translation_locked=True)
    af = af._replace(spin=spin * af.spin)
    flow = np.zeros(3)
    flow[axis] = wind
    alpha = angular_acceleration(af, rotor_speed=omega, wind=tuple(flow))
    mu = vehicle.rolling_moment_coefficient
    assert mu == 1.0e-6
    expected = np.zeros(3)
    expected[axis] = 4 * mu * omega * wind / vehicle.inertia[axis]
    np.testing.assert_allclose(alpha, expected, rtol=1e-9, atol=1e-12)
    axial = angular_acceleration(af, rotor_speed=omega, wind=(0.0, 0.0, wind))
    np.testing.assert_allclose(axial, 0.0, atol=1e-12)


def test_px4_sih_has_no_rolling_moment():
    assert PRESETS["px4-sih"].rolling_moment_coefficient == 0.0
