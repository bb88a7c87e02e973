"""Where does each controller break? RMSE against wind speed on ``wind-path`` and against
payload mass on ``payload-path``, every controller, same seed; a lost run is marked."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundctl.bench.paper import BenchRun, run_outer
from groundctl.bench.scenarios import Scenario, load_scenario
from groundctl.mission.schema import Disturbance

WIND_SPEEDS = (0.0, 2.0, 4.0, 6.0, 8.0)
"""m/s along x, from the start (wind-path's own is 4)."""
PAYLOAD_MASSES = (0.0, 0.2, 0.4, 0.6, 0.8)
"""kg on payload-path's 0.15 m cable, hung at 4 s (its own is 0.5)."""


def _with_wind(scenario: Scenario, speed: float) -> Scenario:
    change = Disturbance(0.0, (("SIM_WIND_N", speed), ("SIM_WIND_E", 0.0), ("SIM_WIND_D", 0.0)),
                         f"wind [{speed:g}, 0, 0] m/s")  # fmt: skip
    return dataclasses.replace(
        scenario, mission=dataclasses.replace(scenario.mission, disturbances=[change])
    )


def _with_payload(scenario: Scenario, mass: float) -> Scenario:
    change = Disturbance(4.0, (("SIM_PLD_LEN", 0.15), ("SIM_PLD_MASS", mass)),
                         f"payload {mass:g} kg")  # fmt: skip
    changes = [change] if mass > 0 else []
    return dataclasses.replace(
        scenario, mission=dataclasses.replace(scenario.mission, disturbances=changes)
    )


SWEEPS: dict[str, tuple[str, str, tuple[float, ...], Callable[[Scenario, float], Scenario]]] = {
    "wind": ("wind-path", "wind speed m/s", WIND_SPEEDS, _with_wind),
    "payload": ("payload-path", "payload mass kg", PAYLOAD_MASSES, _with_payload),
}


def run_sweep(
    kind: str,
    controllers: list[str],
    gains: str,
    tuned: dict[str, dict[str, Any]] | None = None,
    truncate: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[tuple[float, BenchRun]]:
    """(value, run) for every value of the sweep and every controller."""
    name, _, values, vary = SWEEPS[kind]
    base = load_scenario(name)
    out = []
    for value in values:
        scenario = vary(base, value)
        for controller in controllers:
            overrides = (tuned or {}).get(controller) if gains == "tuned" else None
            run = run_outer(scenario, controller, gains, 0, truncate, overrides)
            out.append((value, run))
            if progress is not None:
                result = run.reason if run.lost_control else f"{run.rmse_m:.4f} m"
                progress(f"{kind} {value:g}: {controller}: {result}")
    return out


def format_sweep(kind: str, results: list[tuple[float, BenchRun]]) -> str:
    name, label, values, _ = SWEEPS[kind]
    controllers = list(dict.fromkeys(run.controller for _, run in results))
    lines = [
        f"## RMSE m against {label} ({name}, {results[0][1].gains} gains; LOST: lost control)\n",
        "| controller | " + " | ".join(f"{v:g}" for v in values) + " |",
        "|---|" + "---|" * len(values),
    ]
    for controller in controllers:
        cells = []
        for value in values:
            run = next(r for v, r in results if v == value and r.controller == controller)
            cells.append("LOST" if run.lost_control else f"{run.rmse_m:.4f}")
        lines.append(f"| {controller} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_sweep(kind: str, results: list[tuple[float, BenchRun]], folder: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name, label, _, _ = SWEEPS[kind]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    controllers = list(dict.fromkeys(run.controller for _, run in results))
    ceiling = 2.0
    for i, controller in enumerate(controllers):
        runs = [(v, r) for v, r in results if r.controller == controller]
        ax.semilogy([v for v, _ in runs], [min(r.rmse_m, ceiling) for _, r in runs],
                    "-o", color=f"C{i}", label=controller, ms=4)  # fmt: skip
        lost = [v for v, r in runs if r.lost_control]
        ax.semilogy(lost, [ceiling] * len(lost), "x", color=f"C{i}", ms=10, mew=2)
    ax.set(xlabel=label, ylabel="RMSE m (× at the top: lost control)",
           title=f"{name}: where does each controller break?")  # fmt: skip
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(folder) / f"sweep-{kind}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
