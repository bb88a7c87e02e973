"""A bounded re-tune applied identically to every controller, so that "CFO-MCPCC
wins" cannot be an artefact of one controller being mistuned.

Every controller has a feedback bandwidth and (if it has one) an observer bandwidth.
The search scales both from the published values by the same factors, ``SCALES`` ×
``SCALES``, and keeps the pair with the lowest RMSE on the tuning mission (the still-air
circle of ``missions/circle.toml``, flown as the bench flies: lockstep, through mocap)
among those that keep control. How each controller's parameters scale with a bandwidth
factor ``s`` is written in :func:`groundctl.control.registry.scaled_overrides`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundctl.bench.scenarios import load_scenario
from groundctl.control.registry import make_config, scaled_overrides
from groundctl.control.types import ConfigError

SCALES = (0.25, 0.5, 1.0, 2.0)
"""× the published bandwidth: geometric, a factor 8 around the published setting (1.0)."""
TUNING_MISSION = Path(__file__).resolve().parents[2] / "missions" / "circle.toml"


@dataclass(frozen=True)
class TuneResult:
    controller: str
    feedback_scale: float
    observer_scale: float
    rmse_m: float
    overrides: dict[str, Any]
    grid: list[dict[str, Any]] = field(default_factory=list)
    """Every point tried: scales, RMSE, lost_control, reason."""


def tune(
    name: str,
    scales: tuple[float, ...] = SCALES,
    seed: int = 0,
    truncate: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> TuneResult:
    """The best (s, o) for ``name`` on the tuning mission (see module docstring)."""
    from groundctl.bench.paper import observer_reading, run_outer

    scenario = load_scenario(TUNING_MISSION)
    observers = scales if observer_reading(make_config(name)) != "none" else (1.0,)
    grid: list[dict[str, Any]] = []
    best: tuple[float, float, float] | None = None
    for s in scales:
        for o in observers:
            overrides = scaled_overrides(name, s, o)
            try:
                run = run_outer(scenario, name, "tuned", seed, truncate, overrides)
                rmse, lost, reason = run.rmse_m, run.lost_control, run.reason
            except ConfigError as err:  # e.g. a discretisation the library refuses
                rmse, lost, reason = math.nan, True, f"refused: {err}"
            grid.append({"feedback_scale": s, "observer_scale": o, "rmse_m": rmse,
                         "lost_control": lost, "reason": reason})  # fmt: skip
            if progress is not None:
                progress(f"{name} s {s:g} o {o:g}: {reason if lost else f'{rmse:.4f} m'}")
            if not lost and math.isfinite(rmse) and (best is None or rmse < best[2]):
                best = (s, o, rmse)
    if best is None:
        return TuneResult(name, 1.0, 1.0, math.nan, {}, grid)
    s, o, rmse = best
    return TuneResult(name, s, o, rmse, scaled_overrides(name, s, o), grid)
