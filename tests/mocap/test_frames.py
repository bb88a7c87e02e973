"""Frame conventions: known mocap poses map to the expected NED/FRD poses."""

import math

import numpy as np
import pytest

from groundctl.control.rotations import (
    euler_from_quat,
    quat_conjugate,
    quat_from_euler,
    quat_from_rotation,
    quat_multiply,
)
from groundctl.control.types import ConfigError
from labspec.frames import BODIES, WORLDS, FrameConvention


def axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * axis)])


def test_motive_y_up_known_poses():
    f = FrameConvention("motive-y-up")
    # 1 m along X (north), 1.5 m up (Y), 2 m along Z (east); body level, nose along X
    p, q = f.to_ned(np.array([1.0, 1.5, 2.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(p, [1.0, 2.0, -1.5])
    np.testing.assert_allclose(q, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    # right wing down 10°: about the body's forward axis (+X), taking right (+Z) down (−Y)
    _, q = f.to_ned(np.zeros(3), axis_angle([1, 0, 0], math.radians(10)))
    np.testing.assert_allclose(euler_from_quat(q), (math.radians(10), 0.0, 0.0), atol=1e-12)
    # nose up 5°: about the body's right axis (+Z) taking forward (+X) up (+Y)
    _, q = f.to_ned(np.zeros(3), axis_angle([0, 0, 1], math.radians(5)))
    np.testing.assert_allclose(euler_from_quat(q), (0.0, math.radians(5), 0.0), atol=1e-12)
    # nose to the east: yaw +90° is about down, i.e. −Y in Motive
    _, q = f.to_ned(np.zeros(3), axis_angle([0, -1, 0], math.radians(90)))
    np.testing.assert_allclose(euler_from_quat(q), (0.0, 0.0, math.radians(90)), atol=1e-12)


def test_z_up_enu_known_poses():
    f = FrameConvention("z-up-enu")
    # ENU (east 2, north 1, up 3); nose north = yaw +90° about ENU up, body FLU
    p, q = f.to_ned(np.array([2.0, 1.0, 3.0]), axis_angle([0, 0, 1], math.radians(90)))
    np.testing.assert_allclose(p, [1.0, 2.0, -3.0])
    np.testing.assert_allclose(euler_from_quat(q), (0.0, 0.0, 0.0), atol=1e-12)
    # nose east (ENU yaw 0) is NED yaw +90°
    _, q = f.to_ned(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(euler_from_quat(q), (0.0, 0.0, math.radians(90)), atol=1e-12)


def test_z_up_flu_roll_and_pitch_signs():
    f = FrameConvention("z-up-flu")
    # FLU roll +10° about forward lifts the left wing: right wing down, FRD roll +10°
    _, q = f.to_ned(np.zeros(3), axis_angle([1, 0, 0], math.radians(10)))
    np.testing.assert_allclose(euler_from_quat(q), (math.radians(10), 0.0, 0.0), atol=1e-12)
    # FLU pitch +5° about left is nose down: FRD pitch −5°
    _, q = f.to_ned(np.zeros(3), axis_angle([0, 1, 0], math.radians(5)))
    np.testing.assert_allclose(euler_from_quat(q), (0.0, -math.radians(5), 0.0), atol=1e-12)


@pytest.mark.parametrize("name", ["motive-y-up", "z-up-enu", "z-up-flu", "ned"])
def test_round_trip_with_yaw_offset_and_body_alignment(name):
    f = FrameConvention(name, yaw_offset=0.4, body_alignment=tuple(axis_angle([0, 0, 1], 0.2)))
    q0 = quat_from_euler(0.1, -0.2, 2.9)
    p, q = f.from_ned(np.array([1.0, -2.0, -0.5]), q0)
    p2, q2 = f.to_ned(p, q)
    np.testing.assert_allclose(p2, [1.0, -2.0, -0.5], atol=1e-12)
    np.testing.assert_allclose(q2, q0, atol=1e-12)


@pytest.mark.parametrize("name", ["motive-y-up", "z-up-enu", "z-up-flu", "ned"])
def test_to_ned_is_the_quaternion_composition_of_the_module_docstring(name):
    """``p = Rz(ψ0) W p_m``, ``q = q(Rz(ψ0) W) ⊗ q_m ⊗ q(B)⁻¹`` (w ≥ 0, unit), composed
    here with numpy, against the plain-float map each frame goes through."""
    rng = np.random.default_rng(5)
    align = axis_angle([0.3, -1.0, 0.2], 0.4)
    f = FrameConvention(name, yaw_offset=0.7, body_alignment=tuple(align))
    yaw = np.array([[math.cos(0.7), -math.sin(0.7), 0], [math.sin(0.7), math.cos(0.7), 0],
                    [0, 0, 1]])  # fmt: skip
    world = yaw @ WORLDS[name]
    body = quat_multiply(align, quat_from_rotation(BODIES[name]))
    for _ in range(50):
        position, attitude = rng.normal(size=3) * 3, rng.normal(size=4)
        expected = quat_multiply(quat_multiply(quat_from_rotation(world), attitude),
                                 quat_conjugate(body))  # fmt: skip
        expected /= np.linalg.norm(expected) * np.sign(expected[0])
        for given in ((position, attitude), (tuple(position), tuple(attitude))):
            p, q = f.to_ned(*given)
            np.testing.assert_allclose(p, world @ position, rtol=0, atol=1e-12)
            np.testing.assert_allclose(q, expected, rtol=0, atol=1e-12)


def test_yaw_offset_rotates_the_world_about_down():
    f = FrameConvention("ned", yaw_offset=math.radians(90))
    p, q = f.to_ned(np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(p, [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(euler_from_quat(q)[2], math.radians(90))


def test_bad_conventions_are_errors():
    with pytest.raises(ConfigError, match="unknown mocap frame 'y-down'"):
        FrameConvention("y-down")
    with pytest.raises(ConfigError, match="unit quaternion"):
        FrameConvention(body_alignment=(2.0, 0.0, 0.0, 0.0))
