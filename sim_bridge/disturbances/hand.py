"""An operator's hand turning the disarmed vehicle, as ``groundctl lab-check`` asks
(``sim-bridge --hand START``): held 0.3 m up from where it stood, tilted right and left
(roll ±20°), nose up and down (pitch ±20°), then turned ±60° about down, 6 s each at
0.25 Hz under a sin² window so that rates start and end at zero; then put back."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundctl.control.rotations import quat_conjugate, quat_from_euler, quat_multiply
from groundctl.control.types import Vec

PHASE = 6.0
"""s per movement."""
LIFT = 0.3
"""m above the ground while held."""


@dataclass(frozen=True)
class HandMotion:
    start: float
    """Simulated s at which the hand starts."""
    yaw: float = 0.0
    """rad: the heading the vehicle stood at."""

    @property
    def end(self) -> float:
        return self.start + 3 * PHASE

    def _angles(self, t: float) -> tuple[float, float, float]:
        tau = t - self.start
        if not 0.0 <= tau < 3 * PHASE:
            return 0.0, 0.0, 0.0
        phase, within = divmod(tau, PHASE)
        shape = math.sin(math.pi * within / PHASE) ** 2 * math.sin(2 * math.pi * 0.25 * within)
        amplitudes = (math.radians(20.0), math.radians(20.0), math.radians(60.0))
        angles = [0.0, 0.0, 0.0]
        angles[int(phase)] = amplitudes[int(phase)] * shape
        return angles[0], angles[1], angles[2]

    def holding(self, t: float) -> bool:
        return self.start <= t < self.end

    def attitude(self, t: float) -> Vec:
        roll, pitch, yaw = self._angles(t)
        return quat_from_euler(roll, pitch, self.yaw + yaw)

    def rates(self, t: float, dt: float = 1e-4) -> Vec:
        """Body rates (rad/s, FRD): ``2 q⁻¹ q̇``'s vector part."""
        q0, q1 = self.attitude(t - dt / 2), self.attitude(t + dt / 2)
        dq = quat_multiply(quat_conjugate(q0), q1)
        result: Vec = 2.0 * np.sign(dq[0] or 1.0) * dq[1:] / dt
        return result
