"""Wind sources (DESIGN 5.2). Several add; wind acts through drag on the air-relative
velocity, never as a force of its own.

Uniform sources (the same everywhere, varying in time) are sampled per physics step in
numpy: :class:`ConstantWind`, :class:`WindSchedule`, :class:`Gust`, :class:`Dryden`.
Spatial sources are evaluated at the vehicle inside the compiled loop:
:class:`FanJet` (a round turbulent jet) and :class:`WindTunnel` (a test section).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groundctl.control.jit import compiled
from groundctl.control.types import ConfigError, Vec

Triple = tuple[float, float, float]
FT = 0.3048
KNOT = 0.514444


def _vector(name: str, values: Triple) -> Vec:
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be 3 finite numbers (NED), got {values!r}")
    return arr


@dataclass(frozen=True)
class ConstantWind:
    """A steady wind (NED, m/s: the velocity of the air, e.g. ``(4, 0, 0)`` blows north)."""

    velocity: Triple
    name: str = "constant"

    def __post_init__(self) -> None:
        _vector("wind velocity", self.velocity)

    def sample(self, times: Vec) -> Vec:
        return np.broadcast_to(np.asarray(self.velocity), (len(times), 3)).copy()


@dataclass(frozen=True)
class WindSchedule:
    """Piecewise-constant wind: ``steps`` of ``(t_start, (vn, ve, vd))``; zero before the first."""

    steps: tuple[tuple[float, Triple], ...]
    name: str = "schedule"

    def __post_init__(self) -> None:
        times = [t for t, _ in self.steps]
        if not times or any(not math.isfinite(t) for t in times) or times != sorted(times):
            raise ConfigError(f"wind schedule needs finite, increasing start times, got {times}")
        for _, v in self.steps:
            _vector("wind schedule velocity", v)

    def sample(self, times: Vec) -> Vec:
        starts = np.array([t for t, _ in self.steps])
        values = np.vstack([np.zeros(3)] + [np.asarray(v, dtype=np.float64) for _, v in self.steps])
        return values[np.searchsorted(starts, times, side="right")]


@dataclass(frozen=True)
class Gust:
    """A discrete ``1 − cos`` gust (MIL-F-8785C): from ``start`` over ``duration`` s up to
    ``peak`` (NED, m/s) and back."""

    start: float
    duration: float
    peak: Triple
    name: str = "gust"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start) and math.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"gust needs a finite start and duration > 0, got {self!r}")
        _vector("gust peak", self.peak)

    def sample(self, times: Vec) -> Vec:
        phase = np.clip((times - self.start) / self.duration, 0.0, 1.0)
        shape = 0.5 * (1.0 - np.cos(2.0 * math.pi * phase))
        result: Vec = shape[:, None] * np.asarray(self.peak)[None, :]
        return result


def _dryden_filter(states: Vec, phi: Vec, gamma: Vec, c: Vec, noise: Vec, out: Vec) -> None:
    """Run the three discretised shaping filters over ``noise`` (n × 3 × 2 unit normals):
    ``y_k = C s_k``, ``s_{k+1} = Φ s_k + Γ e_k``."""
    for k in range(noise.shape[0]):
        for axis in range(3):
            s0, s1 = states[axis, 0], states[axis, 1]
            out[k, axis] = c[axis, 0] * s0 + c[axis, 1] * s1
            e0, e1 = noise[k, axis, 0], noise[k, axis, 1]
            states[axis, 0] = phi[axis, 0, 0] * s0 + phi[axis, 0, 1] * s1 + gamma[axis, 0, 0] * e0
            states[axis, 1] = (
                phi[axis, 1, 0] * s0
                + phi[axis, 1, 1] * s1
                + gamma[axis, 1, 0] * e0
                + gamma[axis, 1, 1] * e1
            )


_dryden_filter_c = compiled(_dryden_filter)


@dataclass
class Dryden:
    """MIL-F-8785C Dryden turbulence, low-altitude form, seeded.

    Longitudinal ``H_u = σ_u √(2L_u/πV) / (1 + (L_u/V)s)``, lateral and vertical
    ``H_v = σ_v √(L_v/πV) (1 + √3 (L_v/V)s) / (1 + (L_v/V)s)²``; below 1000 ft
    ``L_w = h``, ``L_u = L_v = h/(0.177 + 0.000823h)^1.2`` (ft) and
    ``σ_w = 0.1 W20``, ``σ_u = σ_v = σ_w/(0.177 + 0.000823h)^0.4``. Frozen turbulence
    at airspeed ``V`` (hover breaks Taylor's hypothesis, so ``V`` is fixed, default
    1 m/s as in goromal/wind-dynamics). The filters are discretised exactly for white
    noise (state transition and its noise covariance), so the sampled process has the
    spectrum's variance and correlation whatever the step. Axes: ``u`` along
    ``heading`` (rad from north), ``v`` to its right, ``w`` down.
    """

    altitude: float = 2.0
    """m above ground (clamped to ≥ 0.5 m)."""
    w20: float = 15.0 * KNOT
    """Wind speed at 20 ft, m/s (light 15 kt, moderate 30 kt, severe 45 kt)."""
    airspeed: float = 1.0
    heading: float = 0.0
    seed: int = 0
    name: str = "dryden"
    rms: float | None = None
    """m/s on every axis, for a flow whose turbulence is known (a tunnel's section)
    instead of the low-altitude σ; with ``scale_length``."""
    scale_length: float | None = None
    """m, the integral length scale on every axis, with ``rms``."""
    sigma: Vec = field(init=False)
    """``(σ_u, σ_v, σ_w)`` m/s."""
    length: Vec = field(init=False)
    """``(L_u, L_v, L_w)`` m."""

    def __post_init__(self) -> None:
        for key in ("altitude", "w20", "airspeed"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"Dryden {key} must be > 0, got {value!r}")
        if (self.rms is None) != (self.scale_length is None):
            raise ConfigError("Dryden rms and scale_length are given together or not at all")
        if self.rms is not None and self.scale_length is not None:
            if not (math.isfinite(self.rms) and self.rms >= 0.0):
                raise ConfigError(f"Dryden rms must be >= 0 m/s, got {self.rms!r}")
            if not (math.isfinite(self.scale_length) and self.scale_length > 0.0):
                raise ConfigError(f"Dryden scale_length must be > 0 m, got {self.scale_length!r}")
            self.sigma = np.full(3, float(self.rms))
            self.length = np.full(3, float(self.scale_length))
        else:
            h_ft = max(self.altitude, 0.5) / FT
            s = 0.177 + 0.000823 * h_ft
            sw = 0.1 * self.w20
            self.sigma = np.array([sw / s**0.4, sw / s**0.4, sw])
            self.length = np.array([h_ft / s**1.2 * FT, h_ft / s**1.2 * FT, h_ft * FT])
        self._rng = np.random.default_rng(self.seed)
        self._states = np.zeros((3, 2))
        self._dt = 0.0

    def _discretise(self, dt: float) -> None:
        """Exact discretisation of each axis's filter in a 2-state companion form."""
        self._phi = np.zeros((3, 2, 2))
        self._gamma = np.zeros((3, 2, 2))
        self._c = np.zeros((3, 2))
        v = self.airspeed
        for axis in range(3):
            sigma, length = self.sigma[axis], self.length[axis]
            a = v / length
            if axis == 0:
                # first order, exactly: variance σ², correlation ρ(τ) = e^{−aτ}
                rho = math.exp(-a * dt)
                self._phi[axis] = [[rho, 0.0], [0.0, 0.0]]
                self._gamma[axis, 0, 0] = sigma * math.sqrt(1.0 - rho * rho)
                self._c[axis] = [1.0, 0.0]
                continue
            # second order: ẍ + 2a ẋ + a² x = n (unit-intensity white noise) has
            # var x = 1/(4a³), var ẋ = 1/(4a), so y = (σ/√a)(a² x + √3 a ẋ) has the
            # shape (1 + √3 s/a)/(1 + s/a)² and variance σ².
            phi, q = _exact_second_order(a, dt)
            self._phi[axis] = phi
            self._gamma[axis] = np.linalg.cholesky(q)
            gain = sigma / math.sqrt(a)
            self._c[axis] = [gain * a * a, gain * math.sqrt(3.0) * a]
        self._dt = dt

    def sample(self, times: Vec) -> Vec:
        """Turbulence at ``times`` (equally spaced and contiguous between calls)."""
        if len(times) == 0:
            return np.zeros((0, 3))
        dt = float(times[1] - times[0]) if len(times) > 1 else (self._dt or 1e-3)
        if not math.isclose(dt, self._dt, rel_tol=1e-9):
            self._discretise(dt)
        noise = self._rng.standard_normal((len(times), 3, 2))
        out = np.empty((len(times), 3))
        _dryden_filter_c(self._states, self._phi, self._gamma, self._c, noise, out)
        c, s = math.cos(self.heading), math.sin(self.heading)
        world = np.empty_like(out)
        world[:, 0] = c * out[:, 0] - s * out[:, 1]
        world[:, 1] = s * out[:, 0] + c * out[:, 1]
        world[:, 2] = out[:, 2]
        return world


def _exact_second_order(a: float, dt: float) -> tuple[Vec, Vec]:
    """``Φ = e^{A dt}`` and ``Q = ∫₀^dt e^{As} B Bᵀ e^{Aᵀs} ds`` for
    ``A = [[0, 1], [−a², −2a]]``, ``B = [0, 1]ᵀ`` (a double pole at ``−a``)."""
    e = math.exp(-a * dt)
    phi = e * np.array([[1.0 + a * dt, dt], [-a * a * dt, 1.0 - a * dt]])
    # e^{As} B = e^{−as} (s, 1 − a s); integrate the outer products in closed form
    # ∫ s² e^{−2as}, ∫ s(1 − as) e^{−2as}, ∫ (1 − as)² e^{−2as} over [0, dt].
    b = 2.0 * a

    def moment(n: int) -> float:
        # ∫₀^dt s^n e^{−b s} ds
        total = 0.0
        term = 1.0
        for k in range(n + 1):
            if k:
                term *= b * dt / k
            total += term
        return math.factorial(n) / b ** (n + 1) * (1.0 - math.exp(-b * dt) * total)

    m0, m1, m2 = moment(0), moment(1), moment(2)
    q11 = m2
    q12 = m1 - a * m2
    q22 = m0 - 2 * a * m1 + a * a * m2
    return phi, np.array([[q11, q12], [q12, q22]])


@dataclass(frozen=True)
class FanJet:
    """An industrial fan: a round turbulent jet from ``position`` along ``axis`` (NED).

    Centreline speed ``U_c = U_0`` in the potential core (``x < B D``), then
    ``U_0 B D / x`` (self-similar decay, B ≈ 5.8); radial profile
    ``U_c exp(−ln2 (r / r_½)²)`` with half-width ``r_½ = D/2 + S x`` (spread S ≈ 0.094;
    Pope, Turbulent Flows, Ch. 5). Nothing behind the fan.
    """

    position: Triple
    axis: Triple
    exit_speed: float
    diameter: float = 0.5
    spread: float = 0.094
    decay: float = 5.8
    name: str = "fan"

    def __post_init__(self) -> None:
        _vector("fan position", self.position)
        ax = _vector("fan axis", self.axis)
        if np.linalg.norm(ax) < 1e-9:
            raise ConfigError("fan axis must be a non-zero vector")
        for key in ("exit_speed", "diameter", "spread", "decay"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0.0) or (key != "exit_speed" and value == 0):
                raise ConfigError(f"fan {key} must be > 0, got {value!r}")

    @classmethod
    def aimed_at(
        cls, target: Triple, distance: float, direction: Triple, speed: float, **kw: float
    ) -> FanJet:
        """A fan ``distance`` m from ``target`` blowing along ``direction`` whose jet has
        ``speed`` m/s at the target (the paper quotes the speed at the vehicle)."""
        d = _vector("fan direction", direction)
        d = d / np.linalg.norm(d)
        position = np.asarray(target) - distance * d
        probe = cls(tuple(position), tuple(d), 1.0, **kw)  # type: ignore[arg-type]
        return cls(tuple(position), tuple(d), speed / probe.centreline(distance), **kw)  # type: ignore[arg-type]

    def centreline(self, x: float) -> float:
        """Centreline speed ratio ``U_c / U_0`` at ``x`` m downstream."""
        core = self.decay * self.diameter
        return 1.0 if x <= core else core / x

    def row(self) -> Vec:
        ax = np.asarray(self.axis, dtype=np.float64)
        ax = ax / np.linalg.norm(ax)
        return np.array(
            [*self.position, *ax, self.exit_speed, self.diameter, self.spread, self.decay]
        )


FAN_COLUMNS = 10


@dataclass(frozen=True)
class WindTunnel:
    """A test section: inside the box ``[lower, upper]`` (NED, m) air moves at ``speed``
    along ``axis``; outside it is still. ``at_level`` maps the paper's levels
    (level 4 = 6 m/s, 1.5 m/s per level)."""

    speed: float
    axis: Triple = (1.0, 0.0, 0.0)
    lower: Triple = (-5.0, -5.0, -5.0)
    upper: Triple = (5.0, 5.0, 5.0)
    name: str = "tunnel"

    LEVEL_SPEED = 1.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and self.speed >= 0.0):
            raise ConfigError(f"wind tunnel speed must be >= 0 m/s, got {self.speed!r}")
        ax = _vector("wind tunnel axis", self.axis)
        if np.linalg.norm(ax) < 1e-9:
            raise ConfigError("wind tunnel axis must be non-zero")
        lo, hi = _vector("tunnel lower", self.lower), _vector("tunnel upper", self.upper)
        if np.any(lo >= hi):
            raise ConfigError(
                f"wind tunnel box needs lower < upper, got {self.lower}, {self.upper}"
            )

    @classmethod
    def at_level(cls, level: int, **kw: Triple) -> WindTunnel:
        if not (1 <= level <= 5):
            raise ConfigError(f"wind tunnel level must be 1..5, got {level!r}")
        return cls(speed=cls.LEVEL_SPEED * level, **kw)  # type: ignore[arg-type]

    def turbulence(self, intensity: float, scale_length: float, seed: int = 0) -> Dryden:
        """The section's turbulence: ``intensity`` × the speed rms on every axis, at the
        integral ``scale_length``, frozen in the mean flow (Taylor's hypothesis holds
        here, the air moving past at ``speed``)."""
        if not (math.isfinite(intensity) and 0.0 <= intensity < 1.0):
            raise ConfigError(f"tunnel turbulence intensity must be in [0, 1), got {intensity!r}")
        ax = np.asarray(self.axis, dtype=np.float64)
        heading = math.atan2(ax[1], ax[0])
        return Dryden(airspeed=max(self.speed, 0.1), heading=heading, seed=seed,
                      name=f"{self.name} turbulence", rms=intensity * self.speed,
                      scale_length=scale_length)  # fmt: skip

    def row(self) -> Vec:
        ax = np.asarray(self.axis, dtype=np.float64)
        return np.array([*self.lower, *self.upper, *(ax / np.linalg.norm(ax)), self.speed])


TUNNEL_COLUMNS = 10


def spatial_wind(position: Vec, fans: Vec, tunnels: Vec, out: Vec) -> None:
    """Add the spatial sources' wind at ``position`` (NED) into ``out``."""
    for i in range(fans.shape[0]):
        dx = position[0] - fans[i, 0]
        dy = position[1] - fans[i, 1]
        dz = position[2] - fans[i, 2]
        along = dx * fans[i, 3] + dy * fans[i, 4] + dz * fans[i, 5]
        if along <= 0.0:
            continue
        r2 = dx * dx + dy * dy + dz * dz - along * along
        diameter, spread, decay = fans[i, 7], fans[i, 8], fans[i, 9]
        core = decay * diameter
        centre = fans[i, 6] * (1.0 if along <= core else core / along)
        half = 0.5 * diameter + spread * along
        speed = centre * math.exp(-math.log(2.0) * max(r2, 0.0) / (half * half))
        out[0] += speed * fans[i, 3]
        out[1] += speed * fans[i, 4]
        out[2] += speed * fans[i, 5]
    for i in range(tunnels.shape[0]):
        inside = True
        for k in range(3):
            if position[k] < tunnels[i, k] or position[k] > tunnels[i, 3 + k]:
                inside = False
        if inside:
            for k in range(3):
                out[k] += tunnels[i, 9] * tunnels[i, 6 + k]


UniformSource = ConstantWind | WindSchedule | Gust | Dryden
SpatialSource = FanJet | WindTunnel
WindSource = UniformSource | SpatialSource
