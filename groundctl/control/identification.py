"""``groundctl identify``'s algorithms: a hovering vehicle's attitude loop and hover
thrust from small, bounded excitations added to its setpoints (pure).

The excitation is three periodic multisines on disjoint bins of one period — roll on
bins ≡ 0 (mod 3), pitch ≡ 1, thrust ≡ 2 — so one hover excites all three and each line
belongs to one input. Over a whole period in steady state, the ratio of the output's and
the input's Fourier coefficients at a line is the loop's frequency response there,
whatever the outer loop holding position adds (it acts on the sent setpoint, which is
the input measured). The attitude-loop model (delay + first or second order,
:class:`~groundctl.control.attitude_loop.AttitudeLoopModel`) is fitted to those points by
least squares on the relative complex error, and the thrust loop to the vertical
acceleration per unit of thrust, ``−(g/h)·e^{−τs}/(1 + Ts)``, whose gain is the hover
thrust ``h``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.types import ConfigError, G, Vec

Complex = npt.NDArray[np.complex128]


@dataclass(frozen=True)
class Multisine:
    """``Σ a_k sin(2π f_k t + φ_k)``, periodic in the excitation's period."""

    frequency_hz: Vec
    amplitude: Vec
    phase: Vec

    def __call__(self, t: float) -> float:
        return float(
            np.sum(self.amplitude * np.sin(2 * math.pi * self.frequency_hz * t + self.phase))
        )


@dataclass(frozen=True)
class Excitation:
    """Roll, pitch (rad) and thrust multisines from ``start`` for ``periods`` periods,
    eased in and out over ``taper`` s; zero outside. The last whole period is analysed."""

    roll: Multisine
    pitch: Multisine
    thrust: Multisine
    start: float
    period: float
    periods: int
    taper: float = 1.0

    @property
    def end(self) -> float:
        """Eased in over ``taper``, whole periods, eased out over ``taper``."""
        return self.start + self.period * self.periods + 2.0 * self.taper

    @property
    def window(self) -> tuple[float, float]:
        """The analysed period: the last whole one, after the transient of the first."""
        last = self.start + self.taper + self.period * (self.periods - 1)
        return last, last + self.period

    def __call__(self, t: float) -> tuple[float, float, float]:
        if not self.start <= t <= self.end:
            return 0.0, 0.0, 0.0
        ease = min(1.0, (t - self.start) / self.taper, (self.end - t) / self.taper)
        weight = 0.5 - 0.5 * math.cos(math.pi * max(ease, 0.0))
        tau = t - self.start - self.taper  # the multisines' own time: whole periods
        return weight * self.roll(tau), weight * self.pitch(tau), weight * self.thrust(tau)


def _lines(period: float, residue: int, low_hz: float, high_hz: float, count: int) -> Vec:
    """About log-spaced line frequencies on bins ≡ ``residue`` (mod 3) of the period."""
    chosen: list[int] = []
    for target in np.geomspace(low_hz * period, high_hz * period, count):
        k = 3 * round((target - residue) / 3) + residue
        while k in chosen or k < 3:
            k += 3
        chosen.append(k)
    lines: Vec = np.array(sorted(chosen)) / period
    return lines


def _multisine(freq: Vec, period: float, peak: float, full_above_hz: float) -> Multisine:
    """Schroeder phases; line amplitudes ∝ f up to ``full_above_hz`` (so the slow lines
    move the vehicle little), scaled so the sum peaks at ``peak`` over its period."""
    k = np.arange(len(freq))
    phase = -math.pi * k * (k - 1) / len(freq)
    weight = np.minimum(1.0, freq / full_above_hz)
    unit = Multisine(freq, weight, phase)
    t = np.linspace(0.0, period, 20 * round(period * freq[-1]) + 1000)
    crest = float(np.max(np.abs([unit(x) for x in t])))
    return Multisine(freq, weight * peak / crest, phase)


def design_excitation(
    start: float,
    tilt_peak: float = math.radians(4.0),
    thrust_peak: float = 0.04,
    period: float = 20.0,
    periods: int = 2,
    low_hz: float = 0.15,
    high_hz: float = 4.0,
    lines: int = 14,
) -> Excitation:
    """The identification excitation: ``lines`` lines per input between ``low_hz`` and
    ``high_hz``, peaks ``tilt_peak`` rad and ``thrust_peak`` (normalised)."""
    if not (0.0 < tilt_peak <= math.radians(10.0)):
        raise ConfigError(
            f"tilt excitation must be in (0, 10] deg, got {math.degrees(tilt_peak)!r}"
        )
    if not (0.0 < thrust_peak <= 0.1):
        raise ConfigError(f"thrust excitation must be in (0, 0.1], got {thrust_peak!r}")
    if periods < 2:
        raise ConfigError("the excitation needs two periods at least: one settles, one is analysed")
    return Excitation(
        _multisine(_lines(period, 0, low_hz, high_hz, lines), period, tilt_peak, 0.4),
        _multisine(_lines(period, 1, low_hz, high_hz, lines), period, tilt_peak, 0.4),
        _multisine(_lines(period, 2, low_hz, high_hz, lines), period, thrust_peak, 0.5),
        start,
        period,
        periods,
    )


def fourier(t: Vec, x: Vec, frequency_hz: Vec) -> Complex:
    """Fourier coefficients of samples ``x`` at times ``t`` (a whole period, near-uniform
    steps; each sample weighted by its step) at ``frequency_hz``."""
    weights = np.gradient(t)
    basis = np.exp(-2j * math.pi * np.outer(frequency_hz, t))
    result: Complex = basis @ ((x - np.mean(x)) * weights)
    return result


def response(t: Vec, u: Vec, y: Vec, frequency_hz: Vec, window: tuple[float, float]) -> Complex:
    """``Y/U`` at the lines over ``window`` (samples of ``t`` inside it)."""
    inside = (t >= window[0]) & (t < window[1])
    if np.count_nonzero(inside) < 20:
        raise ConfigError(f"too few samples in the analysis window {window}")
    ts = t[inside]
    result: Complex = fourier(ts, y[inside], frequency_hz) / fourier(ts, u[inside], frequency_hz)
    return result


@dataclass(frozen=True)
class Fit:
    model: AttitudeLoopModel
    error: float
    """RMS of the relative complex error at the lines (0.1 = 10 %)."""


def excitation_share(sent: Complex, excitation: Complex) -> Vec:
    """Per line, how far the sent setpoint is the excitation itself: ``|E/U|`` clipped
    to 1, and 0 where the position hold adds (or cancels) more than the excitation
    (``|U/E|`` outside [0.5, 2]) — there its own, non-periodic content can dominate."""
    ratio = np.abs(sent / excitation)
    result: Vec = np.where((ratio >= 0.5) & (ratio <= 2.0), np.minimum(1.0, 1.0 / ratio), 0.0)
    return result


def _relative_error(model: AttitudeLoopModel, freq: Vec, measured: Complex, weight: Vec) -> Vec:
    ratio = weight * (model.tilt_response(2 * math.pi * freq) / measured - 1.0)
    return np.concatenate([ratio.real, ratio.imag])


def fit_attitude_loop(
    freq: Vec,
    measured: Complex,
    thrust: AttitudeLoopModel | None = None,
    weight: Vec | None = None,
) -> Fit:
    """The delay + first- or second-order model nearest the measured tilt response, each
    line's relative error weighted by ``weight`` (default 1; see :func:`excitation_share`).
    Both orders are fitted; the second is kept when it cuts the error by a fifth.
    ``thrust`` supplies the thrust-loop fields of the result."""
    w = np.ones(len(freq)) if weight is None else np.asarray(weight, dtype=np.float64)
    if np.count_nonzero(w) < 5:
        raise ConfigError(f"only {np.count_nonzero(w)} usable lines: too few to fit a model")
    from scipy.optimize import least_squares

    base = thrust or AttitudeLoopModel()

    def first(p: Vec) -> AttitudeLoopModel:
        return AttitudeLoopModel(1, float(p[0]), float(p[1]), gain=float(p[2]),
                                 thrust_time_constant=base.thrust_time_constant,
                                 thrust_delay=base.thrust_delay)  # fmt: skip

    def second(p: Vec) -> AttitudeLoopModel:
        return AttitudeLoopModel(2, float(p[0]), 0.0, float(p[1]), float(p[2]), float(p[3]),
                                 base.thrust_time_constant, base.thrust_delay)  # fmt: skip

    fits: list[Fit] = []
    for build, starts, lower, upper in (
        (first, [(0.02, 0.1, 1.0), (0.05, 0.3, 1.0)], (0.0, 0.005, 0.3), (0.3, 2.0, 2.0)),
        (second, [(0.02, 5.0, 0.7, 1.0), (0.02, 12.0, 0.5, 1.0), (0.05, 3.0, 1.0, 1.0)],
         (0.0, 1.0, 0.1, 0.3), (0.3, 60.0, 3.0, 2.0)),
    ):  # fmt: skip
        best = None
        for x0 in starts:
            result = least_squares(
                lambda p, build=build: _relative_error(build(p), freq, measured, w),
                np.array(x0), bounds=(np.array(lower), np.array(upper)),
            )  # fmt: skip
            if best is None or result.cost < best.cost:
                best = result
        assert best is not None
        rms = math.sqrt(2.0 * best.cost / float(np.sum(w**2)))
        fits.append(Fit(build(best.x), rms))
    return fits[1] if fits[1].error < 0.8 * fits[0].error else fits[0]


def fit_drag(freq: Vec, tilt: Complex, position: Complex, sign: float, weight: Vec,
             gravity: float = G) -> float:  # fmt: skip
    """The linear drag ``d`` (1/s) of ``s X = sign·g Θ/(s + d)``: the translational
    response (position ``X``) to the realised tilt ``Θ`` at the lines, ``sign`` −1 for
    pitch → north, +1 for roll → east. Lines weighted by ``weight``, fitted on the
    relative error; 0 when nothing is usable."""
    from scipy.optimize import least_squares

    s = 2j * math.pi * freq

    def error(p: Vec) -> Vec:
        ratio = weight * ((sign * gravity * tilt / (s + p[0])) / (s * position) - 1.0)
        result: Vec = np.concatenate([ratio.real, ratio.imag])
        return result

    if np.count_nonzero(weight) < 3:
        return 0.0
    return float(least_squares(error, np.array([0.3]), bounds=([0.0], [10.0])).x[0])


@dataclass(frozen=True)
class ThrustFit:
    hover_thrust: float
    """``h``: the normalised thrust that hovers, from the loop's gain ``g/h``."""
    time_constant: float
    delay: float
    error: float


def fit_thrust_loop(freq: Vec, accel_per_thrust: Complex, gravity: float = G) -> ThrustFit:
    """``a_z/δT = −(g/h) e^{−τs}/(1 + Ts)`` (NED: more thrust accelerates up, −z)."""
    from scipy.optimize import least_squares

    omega = 2 * math.pi * freq

    def error(p: Vec) -> Vec:
        h, tau, delay = p
        predicted = -(gravity / h) * np.exp(-1j * omega * delay) / (1.0 + 1j * omega * tau)
        ratio = predicted / accel_per_thrust - 1.0
        result: Vec = np.concatenate([ratio.real, ratio.imag])
        return result

    bounds = (np.array([0.05, 0.0, 0.0]), np.array([0.95, 0.5, 0.3]))
    result = least_squares(error, np.array([0.5, 0.03, 0.01]), bounds=bounds)
    h, tau, delay = (float(v) for v in result.x)
    return ThrustFit(h, tau, delay, math.sqrt(2.0 * result.cost / len(freq)))


def hover_thrust(thrust: Vec, roll: Vec, pitch: Vec) -> float:
    """The normalised thrust that balances gravity in a steady hover:
    ``mean(T cos φ cos θ)`` (the vertical part of what was sent)."""
    return float(np.mean(thrust * np.cos(roll) * np.cos(pitch)))
