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
from dataclasses import dataclass, field

import numpy as np

from groundctl.control.rotations import quat_conjugate, quat_from_rotation, quat_multiply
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

    def to_ned(self, position: Vec, attitude: Vec) -> tuple[Vec, Vec]:
        """Mocap position and ``[w, x, y, z]`` attitude (body → mocap world) → NED, FRD → NED."""
        p: Vec = self._world @ np.asarray(position, dtype=np.float64)
        q = quat_multiply(quat_multiply(self._q_world, attitude), quat_conjugate(self._q_body))
        q = q / np.linalg.norm(q)
        return p, (-q if q[0] < 0 else q)

    def from_ned(self, position: Vec, attitude: Vec) -> tuple[Vec, Vec]:
        """The inverse: what this mocap system reports for a NED/FRD pose."""
        p: Vec = self._world.T @ np.asarray(position, dtype=np.float64)
        q = quat_multiply(quat_multiply(quat_conjugate(self._q_world), attitude), self._q_body)
        q = q / np.linalg.norm(q)
        return p, (-q if q[0] < 0 else q)
