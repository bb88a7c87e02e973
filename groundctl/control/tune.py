"""``groundctl tune``: of a controller's bandwidth family (feedback × s, observer × o,
:func:`~groundctl.control.registry.scaled_overrides` from the mission's gains), the set
that meets the margins (30° / 6 dB, :func:`~groundctl.control.stability.check`) with the
best predicted tracking on the mission's trajectory
(:func:`~groundctl.control.prediction.predict`, the same loop model).

For each observer scale the largest feedback scale that meets the margins is found by
bisection (lower bandwidths against the loop's fixed lags keep more margin); the
frontier's sets are then flown through the prediction and the most accurate kept. Where
no set meets with the commanded observer input, the realised one is tried (its observer
leaves the velocity loop).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from groundctl.control.prediction import Prediction, Trajectory, predict
from groundctl.control.registry import controller_spec, scaled_overrides, with_overrides
from groundctl.control.stability import AXES, AxisMargins, Plant, StabilityReport, check
from groundctl.control.types import ConfigError

FEEDBACK_SCALES = (2.0, 1.5, 1.25, 1.0, 0.85, 0.7, 0.6, 0.5, 0.4, 0.3, 0.25)
"""Feedback bandwidth × s tried, fastest first."""
OBSERVER_SCALES = (1.5, 1.0, 0.7, 0.5, 0.35, 0.25)
"""Observer bandwidth × o tried."""
UNCERTAINTY_FLOOR = 0.1
"""The least relative uncertainty of an identified loop's gain and natural frequency."""
DELAY_UNCERTAINTY = 0.01
"""s more delay than identified, in the attitude and the thrust loop, a set must bear."""
LATENCY_UNCERTAINTY = 0.005
"""s more pose latency than assumed, with it: a loaded machine's NatNet stream measured
12 ms late where 5 were assumed, and the flight checks again on what it measures."""


def uncertain_plants(plant: Plant, uncertainty: float) -> list[Plant]:
    """``plant`` and the corners of its identification's uncertainty (relative,
    ``uncertainty``, at least :data:`UNCERTAINTY_FLOOR`): the loop's gain higher; its
    natural frequency lower with more delay in both loops and a later pose stream; its
    gain lower — the order in which they most often bind."""
    e = max(UNCERTAINTY_FLOOR, uncertainty if math.isfinite(uncertainty) else 0.0)
    loop, path = plant.loop, plant.path
    slower = dataclasses.replace(
        loop,
        natural_frequency=loop.natural_frequency * (1 - e),
        time_constant=loop.time_constant * (1 + e),
        delay=loop.delay + DELAY_UNCERTAINTY,
        thrust_delay=loop.thrust_delay + DELAY_UNCERTAINTY,
    )
    later = dataclasses.replace(path, pose_latency=path.pose_latency + LATENCY_UNCERTAINTY)
    return [
        plant,
        dataclasses.replace(plant, loop=dataclasses.replace(loop, gain=loop.gain * (1 + e))),
        dataclasses.replace(plant, loop=slower, path=later),
        dataclasses.replace(plant, loop=dataclasses.replace(loop, gain=loop.gain * (1 - e))),
    ]


POSITION_SCALES = (2.0, 1.5, 1.25, 1.1)
"""The horizontal position gain × p tried on the best sets found: on a loop whose lag
limits the velocity loop, a stiffer position loop may still keep the margins."""
POSITION_GAINS = {"cfo-mcpcc": "k_p", "ieso-mcpcc": "k_p", "px4-pid": "xy_p"}
"""Each family's position gain (a vector's north and east entries are the horizontal)."""


@dataclass(frozen=True)
class Candidate:
    scale: tuple[float, float, float, float]
    """Feedback and observer scales: horizontal, then vertical."""
    overrides: dict[str, Any]
    report: StabilityReport
    prediction: Prediction
    position: float = 1.0
    """The horizontal position gain's extra × p (:data:`POSITION_SCALES`)."""


@dataclass(frozen=True)
class Tuned:
    controller: str
    before: StabilityReport | None
    """The mission's own gains' margins (None: they cannot run at this rate)."""
    before_prediction: Prediction | None
    best: Candidate | None
    """None: no set of the family meets the margins."""
    frontier: tuple[Candidate, ...]
    checks: int
    """Gain sets whose margins were measured."""
    before_robust: bool = False
    """The mission's own gains keep the margins on the uncertainty's corners too."""


def meets(
    name: str, config: Any, plants: Plant | list[Plant], axes: tuple[str, ...] = AXES
) -> StabilityReport | None:
    """:func:`check`'s report on the first of ``plants`` if ``config`` is valid and meets
    the margins on ``axes`` on every one of them (the nominal plant and the corners of its
    uncertainty, :func:`uncertain_plants`); None at the first that misses (the vertical
    first: its fast crossover is judged on the short record, the horizontal's slow one
    often needs the long record too)."""
    plants = plants if isinstance(plants, list) else [plants]
    measured = {}
    for axis in sorted(axes, key=lambda a: a != "vertical"):
        for k, plant in enumerate(plants):
            try:
                report = check(name, config, plant, [axis])
            except ConfigError:  # not valid, or cannot run at this rate
                return None
            if not report.ok:
                return None
            if k == 0:
                measured[axis] = report.axes[0]
    nominal = plants[0]
    return StabilityReport(name, nominal.loop, tuple(measured[a] for a in AXES if a in measured))


Scale = tuple[float, float, float, float]
"""(horizontal feedback, horizontal observer, vertical feedback, vertical observer)."""


def axis_overrides(name: str, scale: Scale, config: Any) -> dict[str, Any] | None:
    """The family's overrides with the horizontal axes (north, east) and the vertical
    scaled apart; None where the family's gains are not per axis and the scales differ."""
    s_h, o_h, s_v, o_v = scale
    horizontal = scaled_overrides(name, s_h, o_h, config)
    if (s_h, o_h) == (s_v, o_v):
        return horizontal
    vertical = scaled_overrides(name, s_v, o_v, config)
    merged: dict[str, Any] = {}
    for key, value in horizontal.items():
        if isinstance(value, list) and len(value) == 3:
            merged[key] = [value[0], value[1], vertical[key][2]]
        elif key.startswith("z_"):
            merged[key] = vertical[key]
        elif key.startswith("xy_"):
            merged[key] = value
        else:
            return None
    return merged


def tune(
    name: str,
    config: Any,
    plant: Plant,
    trajectory: Trajectory,
    window: tuple[float, float],
    progress: Callable[[str], None] | None = None,
    uncertainty: float = 0.0,
) -> Tuned:
    """The gain set of ``name``'s family from ``config`` that meets the margins on
    ``plant`` and on the corners of its identification's relative ``uncertainty``
    (:func:`uncertain_plants`) with the smallest RMSE predicted on ``plant`` along
    ``trajectory`` over ``window``: per axis where the family's gains are (the vertical
    first, then the horizontal with it), else one scale for all."""
    say = progress or (lambda _text: None)
    try:
        before: StabilityReport | None = check(name, config, plant)
        before_prediction: Prediction | None = predict(name, config, plant, trajectory, window)
    except ConfigError:
        before, before_prediction = None, None
    search = _Search(name, config, plant, trajectory, window, say, uncertainty)
    bases: list[dict[str, Any]] = [{}]
    if getattr(config, "observer_input", None) == "commanded":
        bases.append({"observer_input": "realised"})
    split = axis_overrides(name, (1.0, 1.0, 0.5, 0.5), config) is not None
    best: Candidate | None = None
    frontier: list[Candidate] = []
    for base in bases:
        if split:
            vertical = search.axis(base, "vertical", None)
            if vertical is not None:
                frontier = search.axis(base, "horizontal", vertical) or []
        else:
            frontier = search.common(base)
        if frontier:
            frontier += search.position(sorted(frontier, key=lambda c: c.prediction.rmse)[:2])
            best = min(frontier, key=lambda c: c.prediction.rmse)
            break
    robust = before is not None and search._meets(config, AXES) is not None
    return Tuned(name, before, before_prediction, best, tuple(frontier), search.checks, robust)


class _Search:
    """One controller's search: the gain sets measured and flown so far."""

    def __init__(
        self,
        name: str,
        config: Any,
        plant: Plant,
        trajectory: Trajectory,
        window: tuple[float, float],
        say: Callable[[str], None],
        uncertainty: float,
    ) -> None:
        self.name, self.config, self.plant, self.trajectory, self.window, self.say = (
            name, config, plant, trajectory, window, say
        )  # fmt: skip
        self.plants = uncertain_plants(plant, uncertainty)
        self.checks = 0
        self.measured: dict[tuple[str, str], AxisMargins | None] = {}
        """(config, axis) → its margins on every plant, or None: each measured once."""

    def _meets(self, config: Any, axes: tuple[str, ...]) -> StabilityReport | None:
        """:func:`meets`, each axis of each config measured once in the search."""
        found = {}
        for axis in sorted(axes, key=lambda a: a != "vertical"):
            key = (repr(config), axis)
            if key not in self.measured:
                report = meets(self.name, config, self.plants, (axis,))
                self.measured[key] = None if report is None else report.axes[0]
            margins = self.measured[key]
            if margins is None:
                return None
            found[axis] = margins
        return StabilityReport(self.name, self.plant.loop,
                               tuple(found[a] for a in AXES if a in found))  # fmt: skip

    def _config(self, base: dict[str, Any], scale: Scale) -> tuple[dict[str, Any], Any] | None:
        """The overrides (``base``'s, then the scales') and the config they make."""
        scaled = axis_overrides(self.name, scale, self.config)
        if scaled is None:
            return None
        overrides = base | scaled
        try:
            return overrides, with_overrides(self.config, overrides, self.name)
        except ConfigError:
            return None

    def _fastest(
        self, base: dict[str, Any], scale_at: Callable[[float], Scale], axes: tuple[str, ...]
    ) -> Any:
        """The fastest feedback scale meeting the margins on ``axes`` (bisection)."""
        low, high, found = 0, len(FEEDBACK_SCALES), None
        while low < high:  # the first (fastest) scale that meets: index in [low, high]
            middle = (low + high) // 2
            made = self._config(base, scale_at(FEEDBACK_SCALES[middle]))
            self.checks += 1
            report = None if made is None else self._meets(made[1], axes)
            if report is None:
                low = middle + 1
            else:
                high, found = middle, (scale_at(FEEDBACK_SCALES[middle]), made)
        return found

    def _flown(
        self, scale: Scale, made: tuple[dict[str, Any], Any], axes: tuple[str, ...] = AXES
    ) -> Candidate | None:
        """The set measured on ``axes`` again as a whole, and flown through the model."""
        report = self._meets(made[1], axes)
        self.checks += 1
        if report is None:
            return None
        predicted = predict(self.name, made[1], self.plant, self.trajectory, self.window)
        self.say(f"{self.name}: {scale_text(scale)} meets the margins; predicted RMSE "
                 f"{predicted.rmse:.4f} m")  # fmt: skip
        return Candidate(scale, made[0], report, predicted)

    def common(self, base: dict[str, Any]) -> list[Candidate]:
        """One scale for every axis, per observer scale."""
        found = []
        for o in self._observers():
            fastest = self._fastest(base, partial(_common, o), AXES)
            if fastest is not None:
                candidate = self._flown(*fastest)  # measured on every axis already
                if candidate is not None:
                    found.append(candidate)
        return found

    def axis(self, base: dict[str, Any], axis: str, vertical: Candidate | None) -> Any:
        """The vertical's best scales (the horizontal kept), or with ``vertical`` chosen,
        the horizontal's frontier."""
        found = []
        for o in self._observers():
            v = None if vertical is None else vertical.scale
            scale_at = partial(_vertical, o) if v is None else partial(_horizontal, v, o)
            fastest = self._fastest(base, scale_at, (axis,))
            if fastest is not None:
                scale, made = fastest
                candidate = self._flown(scale, made, (axis,) if vertical is None else AXES)
                if candidate is not None:
                    found.append(candidate)
        if vertical is None:
            return min(found, key=lambda c: c.prediction.rmse) if found else None
        return found

    def position(self, best: list[Candidate]) -> list[Candidate]:
        """Each of ``best`` with its horizontal position gain raised as far as the
        margins allow (bisection of :data:`POSITION_SCALES`)."""
        key = POSITION_GAINS.get(self.name)
        if key is None:
            return []
        found = []
        for candidate in best:

            def raised(p: float, c: Candidate = candidate) -> tuple[dict[str, Any], Any] | None:
                value = c.overrides.get(key, getattr(self.config, key))
                gain = ([value[0] * p, value[1] * p, *value[2:]] if isinstance(value, list | tuple)
                        else value * p)  # fmt: skip
                overrides = c.overrides | {key: gain}
                try:
                    return overrides, with_overrides(self.config, overrides, self.name)
                except ConfigError:
                    return None

            low, high, made = 0, len(POSITION_SCALES), None
            while low < high:
                middle = (low + high) // 2
                attempt = raised(POSITION_SCALES[middle])
                self.checks += 1
                if attempt is None or self._meets(attempt[1], ("horizontal",)) is None:
                    low = middle + 1
                else:
                    high, made = middle, attempt
            if made is not None:
                scale = candidate.scale
                flown = self._flown(scale, made)
                if flown is not None:
                    p = POSITION_SCALES[high]
                    self.say(f"{self.name}: with the position gain × {p:g}: predicted RMSE "
                             f"{flown.prediction.rmse:.4f} m")  # fmt: skip
                    found.append(Candidate(scale, made[0], flown.report, flown.prediction, p))
        return found

    def _observers(self) -> tuple[float, ...]:
        return OBSERVER_SCALES if controller_spec(self.name).observer else (1.0,)


def _common(o: float, s: float) -> Scale:
    return (s, o, s, o)


def _vertical(o: float, s: float) -> Scale:
    """The vertical scaled, the horizontal as the mission has it."""
    return (1.0, 1.0, s, o)


def _horizontal(vertical: Scale, o: float, s: float) -> Scale:
    return (s, o, vertical[2], vertical[3])


def scale_text(scale: Scale, position: float = 1.0) -> str:
    s_h, o_h, s_v, o_v = scale
    if (s_h, o_h) == (s_v, o_v):
        text = f"feedback × {s_h:g}, observer × {o_h:g}"
    else:
        text = f"horizontal × {s_h:g}/{o_h:g}, vertical × {s_v:g}/{o_v:g} (feedback/observer)"
    return text + (f", horizontal position gain × {position:g}" if position != 1.0 else "")
