"""Mocap frames → NED/FRD, once, at ingest (DESIGN 2): named, tested conventions.

A convention is a world rotation ``W`` (NED ← mocap world) and a body rotation ``B``
(FRD ← the rigid body's local axes), plus a yaw offset about down. Positions map as
``p = Rz(ψ0) W p_m``; attitudes compose as quaternions,
``q = q(Rz(ψ0) W) ⊗ q_m ⊗ q(B)⁻¹`` — never by swapping Euler angles.

- ``motive-y-up``: Motive's default. Y up; a rigid body created with the vehicle's nose
  along +X has local axes (forward, up, right). World: X → north, Z → east.
- ``z-up-enu``: Z up, X east, Y north (ENU); bodies FLU (forward, left, up).
- ``z-up-flu``: Z up, X forward (north), Y left (west); bodies FLU.
- ``ned``: already NED/FRD.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from groundctl.control.rotations import (
    quat_conjugate,
    quat_from_rotation,
    quat_multiply,
    quat_product_matrices,
)
from groundctl.control.types import ConfigError, Vec

WORLDS = {
    "motive-y-up": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "z-up-enu": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    "z-up-flu": np.diag([1.0, -1.0, -1.0]),
    "ned": np.eye(3),
}
"""``W`` (NED ← mocap world) per convention; rows are N, E, D in mocap coordinates."""

BODIES = {
    "motive-y-up": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "z-up-enu": np.diag([1.0, -1.0, -1.0]),
    "z-up-flu": np.diag([1.0, -1.0, -1.0]),
    "ned": np.eye(3),
}
"""``B`` (FRD ← rigid-body local axes) per convention."""


def _plain(values: Vec | Sequence[float]) -> Sequence[float]:
    """An array's values as Python floats (a sequence passes as it is)."""
    return values.tolist() if isinstance(values, np.ndarray) else values


def _rz(yaw: float) -> Vec:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class FrameConvention:
    """How one mocap system's poses become NED/FRD."""

    name: str = "motive-y-up"
    yaw_offset: float = 0.0
    """rad about down, added after the world rotation (mocap X not along north)."""
    body_alignment: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    """Extra FRD ← body rotation ``[w, x, y, z]`` for a rigid body not aligned with the nose."""
    _world: Vec = field(init=False, repr=False, compare=False)
    _q_world: Vec = field(init=False, repr=False, compare=False)
    _q_body: Vec = field(init=False, repr=False, compare=False)
    _position_map: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False)
    """``W``'s rows as plain floats."""
    _attitude_map: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False)
    """``q_m ↦ q(W) ⊗ q_m ⊗ q(B)⁻¹`` as one 4×4 matrix's rows, plain floats: each frame
    costs 28 multiply-adds and two arrays, not numpy's per-call overhead on small arrays."""

    def __post_init__(self) -> None:
        if self.name not in WORLDS:
            raise ConfigError(f"unknown mocap frame {self.name!r}; known: {', '.join(WORLDS)}")
        if not math.isfinite(self.yaw_offset):
            raise ConfigError(f"yaw_offset must be finite, got {self.yaw_offset!r}")
        align = np.asarray(self.body_alignment, dtype=np.float64)
        if align.shape != (4,) or not abs(np.linalg.norm(align) - 1.0) < 1e-6:
            raise ConfigError(
                f"body_alignment must be a unit quaternion, got {self.body_alignment}"
            )
        world = _rz(self.yaw_offset) @ WORLDS[self.name]
        object.__setattr__(self, "_world", world)
        object.__setattr__(self, "_q_world", quat_from_rotation(world))
        q_body = quat_multiply(align, quat_from_rotation(BODIES[self.name]))
        object.__setattr__(self, "_q_body", q_body)
        left, _ = quat_product_matrices(self._q_world)
        _, right = quat_product_matrices(quat_conjugate(q_body))
        object.__setattr__(self, "_position_map", tuple(map(tuple, world.tolist())))
        object.__setattr__(self, "_attitude_map", tuple(map(tuple, (left @ right).tolist())))

    def to_ned(
        self, position: Vec | Sequence[float], attitude: Vec | Sequence[float]
    ) -> tuple[Vec, Vec]:
        """Mocap position and ``[w, x, y, z]`` attitude (body → mocap world) → NED, FRD → NED."""
        x, y, z = _plain(position)
        (n_x, n_y, n_z), (e_x, e_y, e_z), (d_x, d_y, d_z) = self._position_map
        w, i, j, k = _plain(attitude)
        w_row, i_row, j_row, k_row = self._attitude_map
        qw = w_row[0] * w + w_row[1] * i + w_row[2] * j + w_row[3] * k
        qi = i_row[0] * w + i_row[1] * i + i_row[2] * j + i_row[3] * k
        qj = j_row[0] * w + j_row[1] * i + j_row[2] * j + j_row[3] * k
        qk = k_row[0] * w + k_row[1] * i + k_row[2] * j + k_row[3] * k
        norm = math.hypot(qw, qi, qj, qk) * (-1.0 if qw < 0 else 1.0)
        p = np.array([n_x * x + n_y * y + n_z * z, e_x * x + e_y * y + e_z * z,
                      d_x * x + d_y * y + d_z * z])  # fmt: skip
        return p, np.array([qw / norm, qi / norm, qj / norm, qk / norm])

    def from_ned(self, position: Vec, attitude: Vec) -> tuple[Vec, Vec]:
        """The inverse: what this mocap system reports for a NED/FRD pose."""
        p: Vec = self._world.T @ np.asarray(position, dtype=np.float64)
        q = quat_multiply(quat_multiply(quat_conjugate(self._q_world), attitude), self._q_body)
        q = q / np.linalg.norm(q)
        return p, (-q if q[0] < 0 else q)
