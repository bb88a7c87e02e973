"""Quaternion, Euler and matrix conventions (DESIGN 2: [w, x, y, z], ZYX, body FRD → NED)."""

import math

import numpy as np
import pytest

from groundctl.control.attitude import AttitudeMCPCCConfig
from groundctl.control.rotations import (
    euler_from_quat,
    quat_from_euler,
    quat_multiply,
    quat_product_matrices,
    rotation_from_quat,
    wrap_angle,
)

RNG = np.random.default_rng(11)


def test_euler_quaternion_round_trip_and_matrix_agree():
    for _ in range(1000):
        roll, yaw = RNG.uniform(-math.pi, math.pi, 2)
        pitch = RNG.uniform(-1.5, 1.5)
        q = quat_from_euler(roll, pitch, yaw)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(euler_from_quat(q), (roll, pitch, yaw), atol=1e-9)
        r = rotation_from_quat(q)
        rz = np.array(
            [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
        )
        ry = np.array(
            [
                [math.cos(pitch), 0, math.sin(pitch)],
                [0, 1, 0],
                [-math.sin(pitch), 0, math.cos(pitch)],
            ]
        )
        rx = np.array(
            [[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]]
        )
        np.testing.assert_allclose(r, rz @ ry @ rx, atol=1e-12)


def test_positive_pitch_tips_the_nose_up_and_thrust_backwards():
    # FRD body, NED world: nose (body x) rises, so the thrust (−body z) leans backwards.
    r = rotation_from_quat(quat_from_euler(0.0, math.radians(10), 0.0))
    assert r[2, 0] < 0  # body x has negative down component: nose up
    assert (-r[:, 2])[0] < 0  # thrust points towards −x (south): decelerates northwards


def test_quaternion_product_matrices_are_the_hamilton_product():
    for _ in range(200):
        a, b = RNG.normal(size=4), RNG.normal(size=4)
        left, right = quat_product_matrices(a)
        np.testing.assert_allclose(left @ b, quat_multiply(a, b), rtol=0, atol=1e-12)
        np.testing.assert_allclose(right @ b, quat_multiply(b, a), rtol=0, atol=1e-12)


def test_wrap_angle():
    np.testing.assert_allclose(
        wrap_angle(np.array([math.pi + 0.1, -math.pi - 0.1, 0.3])),
        [-math.pi + 0.1, math.pi - 0.1, 0.3],
    )


def test_attitude_gains_from_poles_are_the_papers():
    config = AttitudeMCPCCConfig.from_poles(8 - 4 * math.sqrt(3), 8 + 4 * math.sqrt(3))
    assert config.k1 == pytest.approx((16.0,) * 3) and config.k2 == pytest.approx((16.0,) * 3)
