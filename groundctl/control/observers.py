"""Disturbance observers: CFO2, CFO3 (the paper's), and the baselines' LESO, IESO, NESO.

Each estimates the lumped unknown ``f`` of a plant ``y⁽ⁿ⁾ = f + a_known`` where
``a_known = b u + f_k`` is what the controller knows it applied. Forward Euler, ordered
as DESIGN 3.4: ``estimate`` uses the current measurement and the pre-update state (its
value goes into ``u_k``); ``advance`` then moves the state with the ``u_k`` actually
applied. Arrays broadcast per axis.

Estimation-error transfer functions ``f̃/f`` (``D`` the characteristic polynomial):
CFO3 ``s³/D`` (Type III), CFO2 ``s²/D`` and IESO ``s²(s + l_e1)/D`` (Type II),
LESO of order n ``s(…)/D`` (Type I).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt

from groundctl.control.poles import (
    EulerBlock,
    bandwidth_gains,
    cfo2_gains,
    cfo3_gains,
    describe,
    ieso_gains,
    monic_roots,
    validate_poles,
)
from groundctl.control.types import ConfigError, Num, Vec, state_like


class FirstOrderObserver(Protocol):
    """Observer of ``ẏ = f + a_known`` with ``y`` measured (velocity loop, eq. 6)."""

    def reset(self, y: Vec, f_hat: npt.ArrayLike = 0.0) -> None: ...

    def estimate(self, y: Vec) -> Vec: ...

    def advance(self, dt: float, y: Vec, known_accel: Vec) -> None: ...


class SecondOrderObserver(Protocol):
    """Observer of ``ÿ = f + a_known`` with angle ``x1`` and rate ``x2`` measured (eq. 7)."""

    def reset(self, x1: Vec, x2: Vec, f_hat: npt.ArrayLike = 0.0) -> None: ...

    def estimate(self, x1: Vec, x2: Vec) -> Vec: ...

    def advance(self, dt: float, x1: Vec, x2: Vec, known_accel: Vec) -> None: ...


def _poles_per_axis(coefficient_rows: list[Vec]) -> npt.NDArray[np.complex128]:
    """Roots of the monic polynomial of each axis, given its coefficient rows."""
    columns = np.broadcast_arrays(*[np.atleast_1d(c) for c in coefficient_rows])
    stacked = np.stack(columns)
    return np.concatenate([monic_roots(stacked[:, i]) for i in range(stacked.shape[1])])


class CFO2(EulerBlock):
    """Second-order CFO for a first-order plant, eq. (20–23).

    ``ż1 = z2 + l e + a_known``, ``ż2 = λ l e``, ``f̂ = z2 + l e`` with ``e = y − z1``;
    poles ``(s + ω)(s + γω)``, the paper's γ = 3 gives ``l = 4ω, λ = 3ω/4``.
    """

    def __init__(self, omega: npt.ArrayLike, dt: float, gamma: float = 3.0) -> None:
        validate_poles("CFO2", "omega", omega)
        validate_poles("CFO2", "gamma", gamma)
        self.l, self.lam = cfo2_gains(omega, gamma)
        super().__init__(
            describe("CFO2", omega=omega, gamma=gamma),
            _poles_per_axis([self.l, self.lam * self.l]),
            dt,
        )
        self.z1 = np.zeros_like(self.l)
        self.z2 = np.zeros_like(self.l)

    def reset(self, y: Vec, f_hat: npt.ArrayLike = 0.0) -> None:
        self.z1 = state_like(y, self.l.shape)
        self.z2 = state_like(f_hat, self.z1.shape)

    def estimate(self, y: Vec) -> Vec:
        result: Vec = self.z2 + self.l * (y - self.z1)
        return result

    def advance(self, dt: float, y: Vec, known_accel: Vec) -> None:
        self._check_step(dt)
        e = y - self.z1
        self.z1 = self.z1 + dt * (self.z2 + self.l * e + known_accel)
        self.z2 = self.z2 + dt * self.lam * self.l * e


class CFO3(EulerBlock):
    """Third-order CFO for a second-order plant, eq. (24, 26, 30, 34).

    With ``L e_o = l2 (x1 − z1) + l1 (x2 − z2)``: ``ż1 = z2``,
    ``ż2 = z3 + L e_o + a_known``, ``ż3 = λ L e_o``, ``f̂ = z3 + L e_o``.
    Poles ``(s + ω_c)(s + αω_c)²``; α = 4 gives ``l1 = 9ω_c, l2 = 12ω_c², λ = 4ω_c/3``.
    """

    def __init__(self, omega_c: npt.ArrayLike, dt: float, alpha: float = 4.0) -> None:
        validate_poles("CFO3", "omega_c", omega_c)
        self.l1, self.l2, self.lam = cfo3_gains(omega_c, alpha)
        coefficients = [self.l1, self.lam * self.l1 + self.l2, self.lam * self.l2]
        super().__init__(
            describe("CFO3", omega_c=omega_c, alpha=alpha), _poles_per_axis(coefficients), dt
        )
        self.z1 = np.zeros_like(self.l1)
        self.z2 = np.zeros_like(self.l1)
        self.z3 = np.zeros_like(self.l1)

    def reset(self, x1: Vec, x2: Vec, f_hat: npt.ArrayLike = 0.0) -> None:
        self.z1 = state_like(x1, self.l1.shape)
        self.z2 = state_like(x2, self.z1.shape)
        self.z3 = state_like(f_hat, self.z1.shape)

    def estimate(self, x1: Vec, x2: Vec) -> Vec:
        return cfo3_estimate(self.z1, self.z2, self.z3, self.l1, self.l2, x1, x2)

    def advance(self, dt: float, x1: Vec, x2: Vec, known_accel: Vec) -> None:
        self._check_step(dt)
        self.z1, self.z2, self.z3 = cfo3_update(
            self.z1, self.z2, self.z3, self.l1, self.l2, self.lam, dt, x1, x2, known_accel
        )


def cfo3_estimate(z1: Num, z2: Num, z3: Num, l1: Num, l2: Num, x1: Num, x2: Num) -> Num:
    """CFO3 kernel, eq. (24): ``f̂ = z3 + L e_o`` with ``L e_o = l2 (x1 − z1) + l1 (x2 − z2)``."""
    return z3 + l2 * (x1 - z1) + l1 * (x2 - z2)


def cfo3_update(
    z1: Num, z2: Num, z3: Num, l1: Num, l2: Num, lam: Num, dt: float, x1: Num, x2: Num, a: Num
) -> tuple[Num, Num, Num]:
    """CFO3 kernel, eq. (24): the state after one forward-Euler step with known input ``a``:
    ``ż1 = z2``, ``ż2 = z3 + L e_o + a``, ``ż3 = λ L e_o``."""
    innovation = l2 * (x1 - z1) + l1 * (x2 - z2)
    return z1 + dt * z2, z2 + dt * (z3 + innovation + a), z3 + dt * lam * innovation


class LESO(EulerBlock):
    """Gao's linear ESO for an n-th-order chain ``y⁽ⁿ⁾ = f + a_known``, ``y`` measured.

    States ``z_0 … z_n`` estimate ``y, ẏ, …, f``: ``ż_k = z_{k+1} + β_{k+1} e`` (with
    ``a_known`` added on ``ż_{n−1}``), ``ż_n = β_{n+1} e``, ``e = y − z_0``, ``f̂ = z_n``.
    ``betas`` has shape ``(n + 1, *axes)``; :meth:`bandwidth` places all poles at ``−ω_o``.
    """

    def __init__(self, betas: npt.ArrayLike, dt: float) -> None:
        b = np.asarray(betas, dtype=np.float64)
        if b.ndim == 0 or b.shape[0] < 2:
            raise ConfigError(f"LESO needs at least two gains (β1, β2), got shape {b.shape}")
        if not np.all(np.isfinite(b)) or np.any(b <= 0.0):
            raise ConfigError(f"LESO gains β must be finite and > 0, got {b.tolist()}")
        self.betas = b
        self.order = b.shape[0] - 1
        super().__init__(describe(f"LESO{self.order + 1}", betas=b), _poles_per_axis(list(b)), dt)
        self.z = np.zeros_like(b)

    @classmethod
    def bandwidth(cls, omega_o: npt.ArrayLike, order: int, dt: float) -> LESO:
        """LESO for an ``order``-th-order plant with every pole at ``−ω_o``."""
        validate_poles("LESO", "omega_o", omega_o)
        return cls(bandwidth_gains(omega_o, order + 1), dt)

    def reset(self, y: Vec, f_hat: npt.ArrayLike = 0.0) -> None:
        y0 = state_like(y, self.betas.shape[1:])
        self.z = np.zeros((self.order + 1, *y0.shape))
        self.z[0] = y0
        self.z[-1] = f_hat

    def estimate(self, y: Vec) -> Vec:
        """``f̂ = z_n``: the LESO has no direct feed-through from ``y``."""
        f_hat: Vec = self.z[-1].copy()
        return f_hat

    def advance(self, dt: float, y: Vec, known_accel: Vec) -> None:
        self._check_step(dt)
        e = y - self.z[0]
        dz = np.empty_like(self.z)
        dz[:-1] = self.z[1:] + self.betas[:-1] * e
        dz[-2] += known_accel
        dz[-1] = self.betas[-1] * e
        self.z = self.z + dt * dz


class IESO(EulerBlock):
    """Improved (Type-II) ESO for a first-order plant ``ẏ = f + a_known``, eq. (25, 29, 33).

    Realises ``G(s) = (l_e2 s + l_e3)/(s²(s + l_e1))`` from ``f`` to ``f̂``: with
    ``e = y − ẑ``, ``ẑ̇ = f̂ + a_known`` and ``f̂ = C(s) e``,
    ``C(s) = (l_e2 s + l_e3)/(s (s + l_e1))`` in states ``w1, w2``
    (``ẇ1 = w2, ẇ2 = −l_e1 w2 + e, f̂ = l_e3 w1 + l_e2 w2``). Then
    ``f̃/f = s²(s + l_e1)/D``. On the attitude loop it runs on the measured rate.
    """

    def __init__(self, omega_e: npt.ArrayLike, dt: float, alpha: float = 4.0) -> None:
        validate_poles("IESO", "omega_e", omega_e)
        validate_poles("IESO", "alpha", alpha)
        self.le1, self.le2, self.le3 = ieso_gains(omega_e, alpha)
        super().__init__(
            describe("IESO", omega_e=omega_e, alpha=alpha),
            _poles_per_axis([self.le1, self.le2, self.le3]),
            dt,
        )
        self.z = np.zeros_like(self.le1)
        self.w1 = np.zeros_like(self.le1)
        self.w2 = np.zeros_like(self.le1)

    def reset(self, y: Vec, f_hat: npt.ArrayLike = 0.0) -> None:
        self.z = state_like(y, self.le1.shape)
        self.w1 = state_like(f_hat, self.z.shape) / self.le3
        self.w2 = np.zeros_like(self.w1)

    def estimate(self, y: Vec) -> Vec:
        return ieso_estimate(self.w1, self.w2, self.le2, self.le3)

    def advance(self, dt: float, y: Vec, known_accel: Vec) -> None:
        self._check_step(dt)
        self.z, self.w1, self.w2 = ieso_update(
            self.z, self.w1, self.w2, self.le1, self.le2, self.le3, dt, y, known_accel
        )


def ieso_estimate(w1: Num, w2: Num, le2: Num, le3: Num) -> Num:
    """IESO kernel, eq. (25): ``f̂ = C(s) e = l_e3 w1 + l_e2 w2``."""
    return le3 * w1 + le2 * w2


def ieso_update(
    z: Num, w1: Num, w2: Num, le1: Num, le2: Num, le3: Num, dt: float, y: Num, a: Num
) -> tuple[Num, Num, Num]:
    """IESO kernel, eq. (25): one forward-Euler step of ``ẑ̇ = f̂ + a`` and of ``C(s)``'s
    states ``ẇ1 = w2, ẇ2 = −l_e1 w2 + (y − ẑ)``."""
    f_hat = le3 * w1 + le2 * w2
    return z + dt * (f_hat + a), w1 + dt * w2, w2 + dt * (y - z - le1 * w2)


class OnRate:
    """Runs a first-order observer on the rate channel ``ẋ2 = f + a_known`` of a
    second-order plant, so it can stand where a :class:`SecondOrderObserver` is expected."""

    def __init__(self, observer: FirstOrderObserver) -> None:
        self.observer = observer

    def reset(self, x1: Vec, x2: Vec, f_hat: npt.ArrayLike = 0.0) -> None:
        self.observer.reset(x2, f_hat)

    def estimate(self, x1: Vec, x2: Vec) -> Vec:
        return self.observer.estimate(x2)

    def advance(self, dt: float, x1: Vec, x2: Vec, known_accel: Vec) -> None:
        self.observer.advance(dt, x2, known_accel)


def fal(e: Vec, alpha: float, delta: float) -> Vec:
    """Han's ``fal``: ``e / δ^(1−α)`` for ``|e| ≤ δ``, else ``|e|^α sign(e)`` (continuous)."""
    linear = e / delta ** (1.0 - alpha)
    power = np.abs(e) ** alpha * np.sign(e)
    result: Vec = np.where(np.abs(e) <= delta, linear, power)
    return result


class NESO(EulerBlock):
    """Han's third-order nonlinear ESO for ``ÿ = f + a_known`` with ``y`` measured (Han 2009).

    ``e = z1 − y``: ``z1 ← z1 + h (z2 − β01 e)``,
    ``z2 ← z2 + h (z3 − β02 fal(e, ½, δ) + a_known)``, ``z3 ← z3 − h β03 fal(e, ¼, δ)``.
    Stability is validated on its linearisation inside ``|e| ≤ δ``, where ``fal`` has slope
    ``δ^(α−1)``: gains ``β01, β02 δ^(−½), β03 δ^(−¾)``.
    """

    def __init__(self, beta01: float, beta02: float, beta03: float, delta: float, dt: float):
        for name, value in (("beta01", beta01), ("beta02", beta02), ("beta03", beta03)):
            validate_poles("NESO", name, value)
        validate_poles("NESO", "delta", delta)
        self.beta = (beta01, beta02, beta03)
        self.delta = delta
        linear = [beta01, beta02 * delta**-0.5, beta03 * delta**-0.75]
        block = describe("NESO linearised in |e| <= delta", betas=self.beta, delta=delta)
        super().__init__(block, monic_roots(linear), dt)
        self.z: Vec = np.zeros((3, 3))

    def reset(self, y: Vec, rate: Vec | None = None, f_hat: npt.ArrayLike = 0.0) -> None:
        """Start on position ``y``, velocity ``rate`` (default 0) and disturbance ``f_hat``."""
        self.z = np.zeros((3, *np.shape(y)))  # (ŷ, ŷ̇, f̂) per axis
        self.z[0] = y
        if rate is not None:
            self.z[1] = rate
        self.z[2] = np.broadcast_to(np.asarray(f_hat, dtype=np.float64), np.shape(y))

    def estimate(self) -> Vec:
        """``(ŷ, ŷ̇, f̂)`` stacked, pre-update."""
        result: Vec = self.z.copy()
        return result

    def advance(self, dt: float, y: Vec, known_accel: Vec) -> None:
        self._check_step(dt)
        b1, b2, b3 = self.beta
        z1, z2, z3 = self.z
        e = z1 - y
        self.z = np.stack(
            [
                z1 + dt * (z2 - b1 * e),
                z2 + dt * (z3 - b2 * fal(e, 0.5, self.delta) + known_accel),
                z3 - dt * b3 * fal(e, 0.25, self.delta),
            ]
        )
