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
