"""Pole placement: physical parameters (ω, ω_c, c, a1/a2, α) → gains (DESIGN 3.2–3.4).

Every gain in the library comes from here. Each helper also returns, or can be checked
against, the continuous-time poles it places, so that a configuration can be validated
against the forward-Euler stability bound ``|1 + p·dt| < 1`` for every pole ``p``
(for real poles: ``|p|·dt < 2``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from groundctl.control.types import ConfigError, Vec, require_dt, require_positive


def _arr(x: npt.ArrayLike) -> Vec:
    return np.asarray(x, dtype=np.float64)


def hod2_gains(c: npt.ArrayLike) -> tuple[Vec, Vec]:
    """Second-order HOD, eq. (36) corrected: ``(s + c)(s + 3c)`` ⇒ ``h1 = 4c, h2 = 3c²``."""
    c = _arr(c)
    return 4.0 * c, 3.0 * c**2


def hod3_gains(c: npt.ArrayLike) -> tuple[Vec, Vec, Vec]:
    """Third-order HOD, eq. (37) corrected: ``(s + c)³`` ⇒ ``h1 = 3c, h2 = 3c², h3 = c³``."""
    c = _arr(c)
    return 3.0 * c, 3.0 * c**2, c**3


def cfo2_gains(omega: npt.ArrayLike, gamma: float = 3.0) -> tuple[Vec, Vec]:
    """Second-order CFO, eq. (22–23): ``s² + l s + λ l = (s + ω)(s + γω)``.

    ``l = (1 + γ)ω``, ``λ = γω/(1 + γ)``; the paper's γ = 3 gives ``l = 4ω, λ = 3ω/4``.
    """
    omega = _arr(omega)
    return (1.0 + gamma) * omega, gamma * omega / (1.0 + gamma)


def cfo3_gains(omega_c: npt.ArrayLike, alpha: float = 4.0) -> tuple[Vec, Vec, Vec]:
    """Third-order CFO, eq. (26, 30, 32, 34) → ``(l1, l2, λ)``.

    Characteristic polynomial ``s³ + l1 s² + (λ l1 + l2) s + λ l2 = (s + ω_c)(s + αω_c)²``.
    A real λ exists only for α ≥ 4 (discriminant ``α³(α − 4)ω_c²``); of the two roots
    for α > 4 this takes the smaller λ. α = 4 gives ``l1 = 9ω_c, l2 = 12ω_c², λ = 4ω_c/3``.
    ``l1`` multiplies the rate innovation, ``l2`` the angle innovation (eq. 24).
    """
    if not (math.isfinite(alpha) and alpha >= 4.0):
        raise ConfigError(f"CFO3 alpha must be >= 4 for a real λ (eq. 32), got {alpha!r}")
    w = _arr(omega_c)
    l1 = (2.0 * alpha + 1.0) * w
    root = math.sqrt(alpha**3 * (alpha - 4.0))
    lam = ((alpha**2 + 2.0 * alpha) - root) * w / (2.0 * (2.0 * alpha + 1.0))
    l2 = (alpha**2 + 2.0 * alpha) * w**2 - lam * l1
    return l1, l2, lam


def ieso_gains(omega_e: npt.ArrayLike, alpha: float = 4.0) -> tuple[Vec, Vec, Vec]:
    """IESO, eq. (25, 29, 31, 33): ``s³ + l_e1 s² + l_e2 s + l_e3 = (s + ω_e)(s + αω_e)²``.

    ``l_e1 = (2α + 1)ω_e, l_e2 = (α² + 2α)ω_e², l_e3 = α²ω_e³`` (α = 4: 9ω_e, 24ω_e², 16ω_e³).
    """
    w = _arr(omega_e)
    return (2.0 * alpha + 1.0) * w, (alpha**2 + 2.0 * alpha) * w**2, alpha**2 * w**3


def bandwidth_gains(omega_o: npt.ArrayLike, count: int) -> Vec:
    """Gao's bandwidth parameterisation: the ``count`` coefficients of ``(s + ω_o)^count``
    below the leading one, ``β_i = C(count, i) ω_o^i``; shape ``(count, *omega_o.shape)``."""
    w = _arr(omega_o)
    return np.stack([math.comb(count, i) * w**i for i in range(1, count + 1)])


def mcpcc2_gains(a1: npt.ArrayLike, a2: npt.ArrayLike) -> tuple[Vec, Vec]:
    """Second-order MCPCC error dynamics, eq. (16, 19): ``s² + k2 s + k1 = (s + a1)(s + a2)``
    ⇒ ``k1 = a1 a2``, ``k2 = a1 + a2``."""
    a1, a2 = _arr(a1), _arr(a2)
    return a1 * a2, a1 + a2


def monic_roots(coefficients: npt.ArrayLike) -> npt.NDArray[np.complex128]:
    """Roots of ``s^n + c1 s^(n-1) + … + cn`` for the lower coefficients ``[c1 … cn]``."""
    roots = np.roots(np.concatenate(([1.0], _arr(coefficients))))
    return np.asarray(roots, dtype=np.complex128)


def euler_max_dt(poles: npt.ArrayLike) -> float:
    """Largest forward-Euler step that keeps every (left half-plane) pole stable:
    ``min 2|Re p|/|p|²``."""
    p = np.asarray(poles, dtype=np.complex128).ravel()
    return float(np.min(2.0 * np.abs(p.real) / np.abs(p) ** 2))


def check_euler_stable(block: str, poles: npt.ArrayLike, dt: float) -> float:
    """Raise ConfigError unless forward Euler at ``dt`` keeps every pole stable.

    Euler maps a continuous pole ``p`` to ``1 + p dt``; stability needs ``|1 + p dt| < 1``,
    i.e. ``dt < 2|Re p|/|p|²`` (``|p| dt < 2`` for real poles). Poles must be in the open
    left half-plane to begin with. Returns the bound, for run-time checks of ``dt``.
    """
    require_dt(dt)
    p = np.asarray(poles, dtype=np.complex128).ravel()
    if not np.all(np.isfinite(p)):
        raise ConfigError(f"{block}: poles must be finite, got {p.tolist()}")
    if np.any(p.real >= 0.0):
        raise ConfigError(f"{block}: every pole must have negative real part, got {p.tolist()}")
    growth = np.abs(1.0 + p * dt)
    if np.any(growth >= 1.0):
        worst = p[int(np.argmax(growth))]
        raise ConfigError(
            f"{block}: forward Euler is unstable at dt = {dt:g} s for pole {worst:.4g} "
            f"(needs dt < 2|Re p|/|p|² = {euler_max_dt(worst):.4g} s; "
            "for real poles |p|·dt < 2)"
        )
    return euler_max_dt(p)


def describe(block: str, **parameters: npt.ArrayLike) -> str:
    """``"CFO2 (omega = 3)"``: a block named with the parameters that set its poles."""
    parts = []
    for name, value in parameters.items():
        arr = np.atleast_1d(np.asarray(value, dtype=np.float64)).ravel()
        shown = (
            f"{arr[0]:g}" if np.all(arr == arr[0]) else "[" + ", ".join(f"{v:g}" for v in arr) + "]"
        )
        parts.append(f"{name} = {shown}")
    return f"{block} ({', '.join(parts)})"


def validate_poles(block: str, name: str, value: npt.ArrayLike) -> None:
    """A pole-location parameter (ω, c, a…) must be finite and positive."""
    try:
        require_positive(f"{block} {name}", value)
    except ConfigError as exc:
        raise ConfigError(f"{exc} (pole locations are positive rad/s)") from None


class EulerBlock:
    """Base of every forward-Euler observer and differentiator: validates the poles it
    places at the nominal ``dt`` and checks each step's ``dt`` against the same bound."""

    def __init__(self, block: str, poles: npt.ArrayLike, dt: float) -> None:
        self.block = block
        self.poles = np.asarray(poles, dtype=np.complex128).ravel()
        self.max_dt = check_euler_stable(block, self.poles, dt)

    def _check_step(self, dt: float) -> None:
        if not (0.0 < dt < self.max_dt):
            raise ValueError(
                f"{self.block}: step dt = {dt!r} s outside (0, {self.max_dt:.4g}) s, "
                "the forward-Euler stability bound of its poles"
            )


def euler_step_bound(owner: object, depth: int = 3) -> float:
    """The longest step (s) every :class:`EulerBlock` held by ``owner`` (in its
    attributes, ``depth`` levels down) takes within its forward-Euler stability bound;
    inf if it holds none. A loop that steps by the measured interval keeps below it."""
    if isinstance(owner, EulerBlock):
        return owner.max_dt
    if depth == 0 or not hasattr(owner, "__dict__"):
        return math.inf
    return min(
        (euler_step_bound(value, depth - 1) for value in vars(owner).values()),
        default=math.inf,
    )
