"""Can this vehicle fly this reference? Checked before arming against the vehicle file
(hover thrust, identified attitude loop) and the mission's limits, each limit beside the
tracking error the loop model predicts there (:mod:`groundctl.control.prediction`).

- thrust: the specific force the reference needs, ``|a − g e_z|``, over ``T_max/m = g/h``
  (``h`` the hover thrust), at most the guard's ``max_thrust``;
- tilt: that force's angle from vertical, at most :data:`TILT_SHARE` of the guard's tilt
  limit (the rest is the controller's);
- speed: at most :data:`~groundctl.mission.schema.MAX_SPEED`;
- jerk: the horizontal jerk is ``g`` times the tilt rate the attitude loop must realise;
  averaged over the loop's time scale ``1/(2π f₄₅)`` (``f₄₅``: where the identified loop
  lags 45°; a step of acceleration is a tilt step, not an infinite rate), at most the
  tilt allowed swung at ``f₄₅``;
- spectrum: the reference's motion above ``f₄₅`` (RMS, m), what the loop cannot follow,
  at most :data:`FAST_MOTION` (or half the mission's ``max_rmse_m``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundctl.control import stability
from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.filters import VelocityFilter
from groundctl.control.prediction import Prediction, predict
from groundctl.control.registry import controller_spec
from groundctl.control.types import ConfigError, G, KnownModel, Vec
from groundctl.mission.schema import MAX_SPEED, Mission

TILT_SHARE = 0.7
"""Of the guard's tilt limit, what a reference may use."""
RATE_HZ = 100.0
"""Samples of the reference per second."""
FAST_MOTION = 0.01
"""m RMS of reference motion above f₄₅ allowed when the mission sets no RMSE."""


@dataclass(frozen=True)
class Limit:
    name: str
    need: float
    """The reference's peak."""
    allowed: float
    unit: str
    at: float
    """s of mission time of the peak."""
    how: str = ""

    @property
    def ok(self) -> bool:
        return self.need <= self.allowed


@dataclass(frozen=True)
class Feasibility:
    limits: tuple[Limit, ...]
    predictions: dict[str, Prediction]
    """Per controller flown: tracking along the reference on the identified loop."""
    skipped: str = ""
    """What was not checked, and why."""

    @property
    def refused(self) -> list[Limit]:
        return [limit for limit in self.limits if not limit.ok]

    def describe(self) -> list[str]:
        """One line per limit, the predicted error at its peak beside it, then the
        predicted tracking per controller."""
        lines = []
        for limit in self.limits:
            near = ", ".join(f"{name} {p.error_near(limit.at) * 1e3:.0f} mm"
                             for name, p in self.predictions.items()
                             if math.isfinite(p.error_near(limit.at)))  # fmt: skip
            mark = "ok" if limit.ok else "OVER"
            lines.append(
                f"  {limit.name:<9} {limit.need:8.3g} {limit.unit:<11} at t = {limit.at:5.1f} s "
                f"(limit {limit.allowed:.3g}{', ' + limit.how if limit.how else ''}) {mark}"
                + (f"; predicted error there {near}" if near else "")
            )
        for name, p in self.predictions.items():
            lines.append(f"  predicted {name}: RMSE {p.rmse:.4f} m, max {p.max_error:.3f} m, "
                         f"peak tilt {p.peak_tilt_deg:.1f}°")  # fmt: skip
        if self.skipped:
            lines.append(f"  not checked: {self.skipped}")
        return lines

    def refusal(self) -> str:
        worst = ", ".join(f"{limit.name} {limit.need:.3g} {limit.unit} at t = {limit.at:.1f} s "
                          f"(limit {limit.allowed:.3g})" for limit in self.refused)  # fmt: skip
        return f"the reference is over the vehicle's limits: {worst}"


def lag_frequency_hz(loop: AttitudeLoopModel, phase_deg: float = 45.0) -> float:
    """Hz where the tilt loop's phase lag first reaches ``phase_deg``."""
    f = np.linspace(0.01, 20.0, 4000)
    phase = np.unwrap(np.angle(loop.tilt_response(2 * math.pi * f)))
    over = np.nonzero(-np.degrees(phase) >= phase_deg)[0]
    return float(f[over[0]]) if len(over) else math.inf


def fast_motion(t: Vec, acceleration: Vec, above_hz: float) -> tuple[float, float]:
    """RMS (m) of the motion whose acceleration is ``acceleration`` (sampled at ``t``,
    from rest to rest) above ``above_hz``, and the time its acceleration peaks."""
    n = len(t)
    spectrum = np.fft.rfft(acceleration, axis=0)
    freq = np.fft.rfftfreq(n, float(t[1] - t[0]))
    fast = freq > above_hz
    position = np.zeros_like(spectrum)
    position[fast] = spectrum[fast] / (2 * math.pi * freq[fast, None]) ** 2
    rms = math.sqrt(2.0 * float((np.abs(position) ** 2).sum())) / n
    high = np.fft.irfft(np.where(fast[:, None], spectrum, 0.0), n, axis=0)
    return rms, float(t[int(np.argmax(np.linalg.norm(high, axis=1)))])


def check_feasibility(
    mission: Mission,
    hover_thrust: float,
    loop: AttitudeLoopModel | None,
    controllers: Sequence[str] = (),
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    path: stability.MeasurementPath | None = None,
) -> Feasibility:
    """The mission's reference from ``start`` against the limits; ``controllers`` flown
    through the prediction on ``loop`` (outer-loop controllers only: PX4's onboard
    position controller is not modelled)."""
    trajectory = mission.trajectory(start)
    t = np.arange(0.0, trajectory.duration, 1.0 / RATE_HZ)
    refs = [trajectory.at(float(x)) for x in t]
    v = np.array([r.velocity for r in refs])
    a = np.array([r.acceleration for r in refs])
    force = a - np.array([0.0, 0.0, G])
    magnitude = np.linalg.norm(force, axis=1)
    thrust = magnitude * hover_thrust / G
    tilt = np.degrees(np.arccos(np.clip(-force[:, 2] / magnitude, -1.0, 1.0)))
    speed = np.linalg.norm(v, axis=1)
    guard = mission.guard
    tilt_allowed = TILT_SHARE * guard.max_tilt_deg

    def peak(name: str, values: Vec, allowed: float, unit: str, how: str = "") -> Limit:
        i = int(np.argmax(values))
        return Limit(name, float(values[i]), allowed, unit, float(t[i]), how)

    share = f"{TILT_SHARE:.0%} of the guard's {guard.max_tilt_deg:g}°"
    limits = [
        peak("thrust", thrust, guard.max_thrust, "of T_max", f"hover thrust {hover_thrust:.3g}"),
        peak("tilt", tilt, tilt_allowed, "°", share),
        peak("speed", speed, MAX_SPEED, "m/s"),
    ]
    predictions: dict[str, Prediction] = {}
    skipped = ""
    if loop is None:
        skipped = "jerk, spectrum and predicted tracking: the vehicle file has no attitude loop"
    else:
        f45 = lag_frequency_hz(loop)
        span = max(1, round(RATE_HZ / (2 * math.pi * f45)))
        jerk = np.zeros(len(t))
        jerk[span:] = np.linalg.norm(a[span:, :2] - a[:-span, :2], axis=1) * RATE_HZ / span
        allowed = G * math.tan(math.radians(tilt_allowed)) * 2 * math.pi * f45
        how = f"the tilt allowed at {f45:.2f} Hz, where the attitude loop lags 45°"
        limits.append(peak("jerk", jerk, allowed, "m/s³", how))
        motion, when = fast_motion(t, a, f45)
        rmse = mission.success.get("max_rmse_m")
        allowed = FAST_MOTION if rmse is None else rmse / 2
        limits.append(Limit("spectrum", motion, allowed, "m RMS", when,
                            f"of the motion above {f45:.2f} Hz"))  # fmt: skip
        window = mission.tracking_window()
        measured = path or stability.MeasurementPath()
        model = KnownModel(mass=1.0, max_thrust=G / hover_thrust)
        for name in controllers:
            spec = controller_spec(name)
            if spec.onboard:
                continue
            rate = mission.rate_hz or spec.rate_hz
            plant = stability.Plant(model, loop, rate, measured, VelocityFilter)
            try:
                predictions[name] = predict(name, mission.config_for(name), plant, trajectory,
                                            window)  # fmt: skip
            except ConfigError as err:
                skipped = f"{name}'s prediction: {err}"
    return Feasibility(tuple(limits), predictions, skipped)
