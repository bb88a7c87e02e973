"""Rotations: quaternions ``[w, x, y, z]`` (body FRD → NED), ZYX Euler angles, matrices.

The quaternion and Euler functions are kernels (:mod:`groundctl.control.jit`).
"""

from __future__ import annotations

import math

import numpy as np

from groundctl.control.types import Vec


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Vec:
    """Unit quaternion of ``R = Rz(ψ) Ry(θ) Rx(φ)``."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quat(q: Vec) -> tuple[float, float, float]:
    """ZYX ``(roll, pitch, yaw)`` of a unit quaternion; pitch clamped at ±π/2."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rotation_from_quat(q: Vec) -> Vec:
    """Rotation matrix (body → world) of a unit quaternion."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0], r[0, 1], r[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r[1, 0], r[1, 1], r[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r[2, 0], r[2, 1], r[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return r


def wrap_angle(angle: Vec | float) -> Vec:
    """Angle(s) wrapped to ``[−π, π)``."""
    result: Vec = (np.asarray(angle, dtype=np.float64) + math.pi) % (2 * math.pi) - math.pi
    return result


def quat_multiply(a: Vec, b: Vec) -> Vec:
    """Hamilton product ``a ⊗ b`` (``[w, x, y, z]``): rotation ``b`` then ``a``."""
    return np.array(
        [
            a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
        ]
    )


def quat_product_matrices(a: Vec) -> tuple[Vec, Vec]:
    """``(L, R)`` with ``a ⊗ b = L @ b`` and ``b ⊗ a = R @ b``: a fixed rotation composed
    with every incoming quaternion becomes one 4×4 product."""
    w, x, y, z = (float(v) for v in a)
    left = np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])
    right = np.array([[w, -x, -y, -z], [x, w, z, -y], [y, -z, w, x], [z, y, -x, w]])
    return left, right


def quat_conjugate(q: Vec) -> Vec:
    """The inverse rotation of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_from_rotation(r: Vec) -> Vec:
    """Unit quaternion (``w ≥ 0``) of a rotation matrix (Shepperd's method)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = np.array(
            [s / 4, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array(
            [(r[2, 1] - r[1, 2]) / s, s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
        )
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array(
            [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s]
        )
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array(
            [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4]
        )
    q = q / np.linalg.norm(q)
    result: Vec = -q if q[0] < 0 else q
    return result
