"""Reference differentiators: the paper's HOD (eq. 35–38) and Han's tracking differentiator.

All are forward-Euler discrete updates (DESIGN 3.4): outputs come from the current input
and the pre-update state, then the state advances. Arrays broadcast per axis.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from groundctl.control.poles import EulerBlock, describe, hod2_gains, hod3_gains, validate_poles
from groundctl.control.types import ConfigError, Num, Vec, require_dt, state_like


class HOD2(EulerBlock):
    """Second-order HOD (eq. 35 with two states, eq. 36 corrected, eq. 38).

    ``ż1 = z2 + h1 (y − z1)``, ``ż2 = h2 (y − z1)``; outputs ``ŷ = z1`` and
    ``ŷ̇ = z2 + h1 (y − z1)``. Poles ``(s + c)(s + 3c)``: ``h1 = 4c, h2 = 3c²``.
    """

    def __init__(self, c: npt.ArrayLike, dt: float) -> None:
        validate_poles("HOD2", "c", c)
        c = np.asarray(c, dtype=np.float64)
        super().__init__(describe("HOD2", c=c), np.concatenate([-c.ravel(), -3.0 * c.ravel()]), dt)
        self.h1, self.h2 = hod2_gains(c)
        self.z1 = np.zeros_like(c)
        self.z2 = np.zeros_like(c)

    def reset(self, y: npt.ArrayLike, rate: npt.ArrayLike = 0.0) -> None:
        """Start at rest on ``y`` with derivative ``rate``."""
        self.z1 = state_like(y, self.h1.shape)
        self.z2 = state_like(rate, self.z1.shape)

    def step(self, dt: float, y: Vec) -> tuple[Vec, Vec]:
        """One step: returns ``(ŷ, ŷ̇)`` for input ``y``, then advances the state."""
        self._check_step(dt)
        e = y - self.z1
        value = self.z1
        rate = self.z2 + self.h1 * e
        self.z1 = value + dt * rate
        self.z2 = self.z2 + dt * self.h2 * e
        return value, rate


class HOD3(EulerBlock):
    """Third-order HOD (eq. 35, 37 corrected, 38).

    ``ż1 = z2 + h1 e``, ``ż2 = z3 + h2 e``, ``ż3 = h3 e`` with ``e = y − z1``; outputs
    ``ŷ = z1``, ``ŷ̇ = z2 + h1 e``, ``ŷ̈ = z3 + h2 e``. Poles ``(s + c)³``.
    """

    def __init__(self, c: npt.ArrayLike, dt: float) -> None:
        validate_poles("HOD3", "c", c)
        c = np.asarray(c, dtype=np.float64)
        super().__init__(describe("HOD3", c=c), np.tile(-c.ravel(), 3), dt)
        self.h1, self.h2, self.h3 = hod3_gains(c)
        self.z1 = np.zeros_like(c)
        self.z2 = np.zeros_like(c)
        self.z3 = np.zeros_like(c)

    def reset(self, y: npt.ArrayLike) -> None:
        """Start at rest on ``y``."""
        self.z1 = state_like(y, self.h1.shape)
        self.z2 = np.zeros_like(self.z1)
        self.z3 = np.zeros_like(self.z1)

    def step(self, dt: float, y: Vec) -> tuple[Vec, Vec, Vec]:
        """One step: returns ``(ŷ, ŷ̇, ŷ̈)`` for input ``y``, then advances the state."""
        self._check_step(dt)
        value, rate, accel, self.z1, self.z2, self.z3 = hod3_update(
            self.z1, self.z2, self.z3, self.h1, self.h2, self.h3, dt, y
        )
        return value, rate, accel


def hod3_update(
    z1: Num, z2: Num, z3: Num, h1: Num, h2: Num, h3: Num, dt: float, y: Num
) -> tuple[Num, Num, Num, Num, Num, Num]:
    """HOD3 kernel (eq. 35, 37 corrected): ``(ŷ, ŷ̇, ŷ̈)`` from the pre-update state and
    input ``y``, then the forward-Euler state ``(z1, z2, z3)`` after ``dt``."""
    e = y - z1
    rate = z2 + h1 * e
    accel = z3 + h2 * e
    return z1, rate, accel, z1 + dt * rate, z2 + dt * accel, z3 + dt * h3 * e


def _fsg(x: Vec, d: Vec | float) -> Vec:
    gate: Vec = (np.sign(x + d) - np.sign(x - d)) / 2.0
    return gate


def fhan(x1: Vec, x2: Vec, r: float, h: float) -> Vec:
    """Han's discrete time-optimal synthesis function (Han 2009, IEEE TIE 56(3)).

    The acceleration (bounded by ``r``) that drives ``(x1, x2)`` of ``ẋ1 = x2, ẋ2 = u``
    to the origin fastest, with filter/precision factor ``h``.
    """
    d = r * h * h
    a0 = h * x2
    y = x1 + a0
    a1 = np.sqrt(d * (d + 8.0 * np.abs(y)))
    a2 = a0 + np.sign(y) * (a1 - d) / 2.0
    sy = _fsg(y, d)
    a = (a0 + y) * sy + a2 * (1.0 - sy)
    sa = _fsg(a, d)
    result: Vec = -r * (a / d) * sa - r * np.sign(a) * (1.0 - sa)
    return result


class HanTD:
    """Han's tracking differentiator: ``v1 ← v1 + h v2``, ``v2 ← v2 + h fhan(v1 − v, v2, r, h0)``.

    ``r`` (speed factor) bounds the tracked signal's acceleration; ``h0 ≥ h`` is the filter
    factor. Outputs the tracked signal ``v1`` and its derivative ``v2``.
    """

    def __init__(self, r: float, h0: float, dt: float) -> None:
        require_dt(dt)
        if not (np.isfinite(r) and r > 0.0):
            raise ConfigError(f"Han TD r must be > 0, got {r!r}")
        if not (np.isfinite(h0) and h0 >= dt):
            raise ConfigError(f"Han TD filter factor h0 must be >= dt = {dt:g} s, got {h0!r}")
        self.r = r
        self.h0 = h0
        self.v1: Vec = np.zeros(3)
        self.v2: Vec = np.zeros(3)

    def reset(self, v: Vec, rate: Vec | None = None) -> None:
        """Start on ``v`` with derivative ``rate`` (default 0)."""
        self.v1 = np.array(v, dtype=np.float64)
        self.v2 = np.zeros_like(self.v1) if rate is None else np.array(rate, dtype=np.float64)

    def step(self, dt: float, v: Vec) -> tuple[Vec, Vec]:
        """One step toward input ``v``: returns the pre-update ``(v1, v2)``."""
        v1, v2 = self.v1, self.v2
        self.v1 = v1 + dt * v2
        self.v2 = v2 + dt * fhan(v1 - v, v2, self.r, self.h0)
        return v1, v2
