"""A bounded re-tune applied identically to every controller, so that "CFO-MCPCC
wins" cannot be an artefact of one controller being mistuned.

Every controller has a feedback bandwidth and (if it has one) an observer bandwidth.
The search scales both from the published values by the same factors, ``SCALES`` ×
``SCALES``, and keeps the pair with the lowest RMSE on the tuning mission (the still-air
circle of ``missions/circle.toml``, flown as the bench flies: lockstep, through mocap)
among those that keep control. How each controller's parameters scale with a bandwidth
factor ``s`` is written in :func:`scaled_overrides`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundctl.bench.scenarios import load_scenario
from groundctl.control.registry import make_config
from groundctl.control.types import ConfigError

SCALES = (0.25, 0.5, 1.0, 2.0)
"""× the published bandwidth: geometric, a factor 8 around the published setting (1.0)."""
TUNING_MISSION = Path(__file__).resolve().parents[2] / "missions" / "circle.toml"


def scaled_overrides(name: str, s: float, o: float) -> dict[str, Any]:
    """Config overrides for ``name`` with feedback bandwidth × ``s`` and observer
    bandwidth × ``o``: gains that are rates scale by the factor, products of two rates
    by its square (an ESO's β2 = ω², β3 = ω³), time constants by its inverse."""
    base = make_config(name)
    if name in ("cfo-mcpcc", "ieso-mcpcc"):
        return {
            "k_p": [k * s for k in base.k_p],
            "k_v": [k * s for k in base.k_v],
            "hod_c": [c * s for c in base.hod_c],
            "observer_omega": [w * o for w in base.observer_omega],
        }
    if name == "ladrc":
        b1, b2 = base.eso_betas
        return {"k_a1": base.k_a1 * s, "k_a2": base.k_a2 * s, "eso_betas": [b1 * o, b2 * o * o]}
    if name == "nladrc":
        return {
            "h_nlsef": base.h_nlsef / s,
            "beta01": base.beta01 * o,
            "beta02": base.beta02 * o**2,
            "beta03": base.beta03 * o**3,
        }
    if name == "nlmpc":
        b1, b2 = base.disturbance_betas
        return {"r_input": base.r_input / s**2, "disturbance_betas": [b1 * o, b2 * o * o]}
    if name == "px4-pid":  # no observer: o has no meaning, the search is over s alone
        keys = ("xy_p", "z_p", "xy_vel_p", "xy_vel_i", "xy_vel_d", "z_vel_p", "z_vel_i", "z_vel_d")
        return {key: getattr(base, key) * s for key in keys}
    raise ConfigError(f"no bandwidth scaling for controller {name!r}")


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
    from groundctl.bench.paper import run_outer

    scenario = load_scenario(TUNING_MISSION)
    observers = (1.0,) if name == "px4-pid" else scales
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
