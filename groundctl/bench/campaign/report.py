"""``groundctl campaign report OUT``: a campaign's stored flights as probabilities and
distributions — per controller and gain set, the probability of losing control with
its 95 % (Wilson) interval and the RMSE median and p95 of the flights that kept
control — and plots of both against wind speed, payload mass and model error."""

from __future__ import annotations

import math
import os
import platform
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.bench.campaign.store import ResultStore
from groundctl.control.registry import CONTROLLERS

Z95 = 1.959963984540054
"""The standard normal's 97.5 % quantile."""


def wilson(lost: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval for ``lost`` of ``n`` (95 % by default): it stays inside
    [0, 1] and is not empty at 0 or ``n`` lost, unlike the normal approximation."""
    if n == 0:
        return math.nan, math.nan
    p = lost / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class Summary:
    """One group of flights (a controller under a gain set, maybe one condition)."""

    flights: int
    lost: int
    refused: int
    loss_interval: tuple[float, float]
    rmse_median: float
    rmse_p95: float
    observer_error_median: float

    @property
    def loss_probability(self) -> float:
        return self.lost / self.flights if self.flights else math.nan


def summarise(rows: list[dict[str, Any]]) -> Summary:
    """Refused flights (a setting the library refuses) are counted apart, not as losses;
    RMSE and the observer's error are over the flights that kept control."""
    flown = [r for r in rows if r["status"] != "refused"]
    lost = sum(bool(r["lost_control"]) for r in flown)
    kept = [r for r in flown if not r["lost_control"] and r["rmse_m"] is not None]
    rmse = np.array([r["rmse_m"] for r in kept], dtype=float)
    fhat = np.array(
        [
            math.sqrt(sum(r[f"fhat_error_{a}"] ** 2 for a in "xyz"))
            for r in kept
            if all(r[f"fhat_error_{a}"] is not None for a in "xyz")
        ],
        dtype=float,
    )
    return Summary(
        len(flown),
        lost,
        len(rows) - len(flown),
        wilson(lost, len(flown)),
        float(np.median(rmse)) if len(rmse) else math.nan,
        float(np.percentile(rmse, 95)) if len(rmse) else math.nan,
        float(np.median(fhat)) if len(fhat) else math.nan,
    )


def thrust_to_weight_error(row: dict[str, Any]) -> float:
    """The model error an outer loop meets first: the flown thrust-to-weight ratio over
    the described one, minus 1 (the hover throttle is off by its inverse)."""
    return (1 + row["thrust_error"]) / (1 + row["mass_error"]) - 1


AXES: dict[str, tuple[str, Callable[[dict[str, Any]], float | None]]] = {
    "wind_speed": ("wind speed m/s", lambda r: r["wind_speed"]),
    "payload_mass": ("payload mass kg", lambda r: r["payload_mass"]),
    "model_error": ("thrust-to-weight error (flown / described − 1)", thrust_to_weight_error),
    "hover_thrust_error": (
        "hover thrust error (flown / the vehicle file's − 1)",
        lambda r: r.get("hover_thrust_error") if r.get("vehicle") else None,
    ),
    "mocap_dropout": ("mocap frames lost (fraction)", lambda r: r["mocap_dropout"]),
}
"""What the plots put on x (a row without the factor is left out of that plot)."""
BINS = 5
"""A factor with more distinct values than ``2 × BINS`` is binned by quantile."""


def _order(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    groups = {(r["gains"], r["controller"]) for r in rows}
    rank = {name: i for i, name in enumerate(CONTROLLERS)}
    return sorted(groups, key=lambda g: (g[0], rank.get(g[1], 99)))


def _fmt(value: float, digits: int = 3) -> str:
    return "—" if not math.isfinite(value) else f"{value:.{digits}f}"


def _table(title: str, groups: dict[tuple[str, str], list[dict[str, Any]]]) -> list[str]:
    lines = [
        title,
        "",
        "| gains | controller | flights | lost | P(lost control) [95 % interval] | "
        "RMSE median m | RMSE p95 m | f̂ error median m/s² |",
        "|---|---|---|---|---|---|---|---|",
    ]
    if any(r["gains_flown"] != r["gains"] for rows in groups.values() for r in rows):
        lines[2:2] = [
            "`mission (= published)`: the scenario file writes no gains for that "
            "controller, so it flies its published ones (with other seeds).",
            "",
        ]
    for (gains, controller), rows in groups.items():
        s = summarise(rows)
        low, high = s.loss_interval
        refused = f" (+{s.refused} refused)" if s.refused else ""
        flown = sorted({r["gains_flown"] for r in rows})
        shown = gains if flown == [gains] else f"{gains} (= {', '.join(flown)})"
        lines.append(
            f"| {shown} | {controller} | {s.flights}{refused} | {s.lost} | "
            f"{_fmt(s.loss_probability)} [{_fmt(low)}, {_fmt(high)}] | "
            f"{_fmt(s.rmse_median, 4)} | {_fmt(s.rmse_p95, 4)} | "
            f"{_fmt(s.observer_error_median)} |"
        )
    return [*lines, ""]


def levels(rows: list[dict[str, Any]], axis: str) -> list[tuple[float, list[dict[str, Any]]]]:
    """(x, rows) along ``axis``: by value when it has few, else by quantile bin (x the
    bin's median)."""
    value = AXES[axis][1]
    points = [(value(r), r) for r in rows]
    points = [(v, r) for v, r in points if v is not None and math.isfinite(v)]
    distinct = sorted({v for v, _ in points})
    if len(distinct) <= 2 * BINS:
        return [(x, [r for v, r in points if v == x]) for x in distinct]
    edges = np.quantile([v for v, _ in points], np.linspace(0, 1, BINS + 1))
    out = []
    for i in range(BINS):
        last = i == BINS - 1
        members = [
            (v, r)
            for v, r in points
            if edges[i] <= v and (v <= edges[i + 1] if last else v < edges[i + 1])
        ]
        if members:
            out.append((float(np.median([v for v, _ in members])), [r for _, r in members]))
    return out


def varying_axes(rows: list[dict[str, Any]]) -> list[str]:
    """The plot axes along which the stored flights differ."""
    return [axis for axis in AXES if len(levels(rows, axis)) > 1]


def plot_axis(rows: list[dict[str, Any]], axis: str, folder: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label = AXES[axis][0]
    gain_sets = sorted({r["gains"] for r in rows})
    fig, panes = plt.subplots(len(gain_sets), 2, figsize=(11, 3.6 * len(gain_sets)), squeeze=False)
    rank = {name: i for i, name in enumerate(CONTROLLERS)}
    for g, gains in enumerate(gain_sets):
        loss, rmse = panes[g]
        names = sorted(
            {r["controller"] for r in rows if r["gains"] == gains}, key=lambda n: rank.get(n, 99)
        )
        for name in names:
            colour = f"C{rank.get(name, 9)}"
            group = [r for r in rows if r["gains"] == gains and r["controller"] == name]
            points = [(x, summarise(members)) for x, members in levels(group, axis)]
            xs = np.array([x for x, _ in points])
            p = np.array([s.loss_probability for _, s in points])
            low = np.array([s.loss_interval[0] for _, s in points])
            high = np.array([s.loss_interval[1] for _, s in points])
            below, above = np.maximum(p - low, 0.0), np.maximum(high - p, 0.0)  # rounding
            loss.errorbar(
                xs, p, yerr=[below, above], fmt="-o", ms=3, capsize=2, color=colour, label=name
            )
            rmse.semilogy(
                xs,
                [s.rmse_median for _, s in points],
                "-o",
                ms=3,
                color=colour,
                label=f"{name} median",
            )
            rmse.semilogy(xs, [s.rmse_p95 for _, s in points], ":", color=colour)
        loss.set(
            xlabel=label,
            ylabel="P(lost control)",
            ylim=(-0.03, 1.03),
            title=f"{gains} gains: probability of losing control (95 % interval)",
        )
        rmse.set(
            xlabel=label,
            ylabel="RMSE m (kept control)",
            title=f"{gains} gains: RMSE median (solid), p95 (dotted)",
        )
        for pane in (loss, rmse):
            pane.grid(alpha=0.3, which="both")
        loss.legend(fontsize=7)
    fig.tight_layout()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"campaign-{axis.replace('_', '-')}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _machine() -> str:
    return f"{platform.node()} ({platform.machine()}, {os.cpu_count()} CPUs)"


def report(folder: str | Path, plots: Path | None = None) -> tuple[str, list[Path]]:
    """The report's markdown body and its plots (written to ``plots``, default
    ``folder/plots``)."""
    store = ResultStore(folder, read_only=True)
    try:
        rows = store.rows()
        runs = store.runs()
        scaling = store.scaling()
        source = store.source()
    finally:
        store.close()
    if not rows:
        return f"No flights stored in {folder} yet.\n", []
    by_group: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        by_group[(row["gains"], row["controller"])].append(row)
    ordered = {g: by_group[g] for g in _order(rows)}
    lost = sum(bool(r["lost_control"]) for r in rows)
    runs = runs + _unrecorded_run(rows, runs)
    flown_seconds = sum(r["run_seconds"] for r in runs)
    flown = sum(r["flights"] for r in runs)
    rate = f", {3600 * flown / flown_seconds:,.0f} flights an hour" if flown_seconds > 0 else ""
    lines = [
        f"{len(rows)} flights of `{source}` ({lost} lost control), stored in "
        f"`{Path(folder) / 'flights.duckdb'}`; vehicle: {_vehicles(rows)}, not PX4; every "
        "flight decided by groundctl's flight core, lost control = its guard tripped (then "
        "it held and landed, in the simulator).",
        "",
        f"Runs: {len(runs)}, {flown} flights flown in {flown_seconds / 60:.1f} min of wall "
        f"time{rate}" + (f" ({', '.join(_run_line(r) for r in runs)})" if runs else "") + ".",
        "",
    ]
    lines += _table("## Every flight, per controller and gain set", ordered)
    for scenario in sorted({r["scenario"] for r in rows}):
        subset = {g: [r for r in rs if r["scenario"] == scenario] for g, rs in ordered.items()}
        subset = {g: rs for g, rs in subset.items() if rs}
        lines += _table(f"## {scenario}", subset)
    if scaling:
        lines += _scaling_table(scaling)
    plot_folder = plots or Path(folder) / "plots"
    paths = [plot_axis(rows, axis, plot_folder) for axis in varying_axes(rows)]
    return "\n".join(lines), paths


def _vehicles(rows: list[dict[str, Any]]) -> str:
    """What the flights flew on: sim-bridge's 6-DOF vehicle, vehicle files, or both."""
    files = sorted({str(r["vehicle"]) for r in rows if r.get("vehicle")})
    said = []
    if any(not r.get("vehicle") for r in rows):
        said.append(
            "sim-bridge's lockstep simulation (sim_bridge.lockstep: the 6-DOF model "
            "sim-bridge flies and its model of PX4, seen through the loopback path's mocap)"
        )
    if files:
        said.append(
            f"the vehicle file{'s' if len(files) > 1 else ''} {', '.join(files)} "
            "(sim_bridge.identified: its identified attitude loop over a point mass with its "
            "drag, sim-bridge's model of PX4 around it, seen through the loopback path's mocap)"
        )
    return "; ".join(said)


def _unrecorded_run(rows: list[dict[str, Any]], runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The flights no run record counts (stored by a run killed before groundctl kept
    runs on record as they went), as one run timed by the flights' own clocks: from the
    first one's start (finish minus its wall time) to the last one's finish."""
    inside = [(r["started_at"], r["finished_at"]) for r in runs]
    orphans = [r for r in rows if not any(a <= r["finished_at"] <= b + 1.0 for a, b in inside)]
    if not orphans:
        return []
    start = min(r["finished_at"] - r["wall_s"] for r in orphans)
    end = max(r["finished_at"] for r in orphans)
    hosts = sorted({r["worker"].split(":")[0] for r in orphans})
    return [
        {
            "flights": len(orphans),
            "workers": len({r["worker"] for r in orphans}),
            "host": ", ".join(hosts),
            "run_seconds": end - start,
            "stopped": True,
            "unrecorded": True,
        }
    ]


def _run_line(run: dict[str, Any]) -> str:
    if run.get("unrecorded"):
        return (
            f"{run['flights']} by a killed run with no record (groundctl then kept runs on "
            "record only at their end), on "
            f"{run['workers']} workers of {run['host']} in {run['run_seconds'] / 60:.1f} "
            "min by the flights' own clocks"
        )
    stopped = ", stopped" if run["stopped"] else ""
    return (
        f"{run['flights']} on {run['workers']} CPUs of {run['host']} in "
        f"{run['run_seconds'] / 60:.1f} min{stopped}"
    )


def _scaling_table(scaling: list[dict[str, Any]]) -> list[str]:
    lines = [
        "## Scaling (`groundctl campaign scaling`)",
        "",
        "The same flights in a plain loop in one process and as Ray tasks with 1 and 2 "
        "workers, each timed after its workers are warm (start-up apart).",
        "",
        "| measured | host | flights | loop flights/s | Ray 1 worker | Ray 2 workers | "
        "2 / 1 workers | Ray's overhead per flight | Ray start-up s (1, 2) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in scaling:
        overhead = s["serial_per_s"] / s["ray1_per_s"] - 1
        lines.append(
            f"| {time.strftime('%Y-%m-%d %H:%M', time.gmtime(s['measured_at']))} | {s['host']} | "
            f"{s['flights']} | {s['serial_per_s']:.3f} | {s['ray1_per_s']:.3f} | "
            f"{s['ray2_per_s']:.3f} | {s['ray2_per_s'] / s['ray1_per_s']:.2f}× | "
            f"{overhead:+.1%} | {s['startup1_s']:.1f}, {s['startup2_s']:.1f} |"
        )
    return [*lines, ""]


def write_report(folder: str | Path, argv: list[str], markdown: Path | None = None) -> Path:
    """Write the report to ``markdown`` (default ``folder/report.md``), plots beside it."""
    path = markdown or Path(folder) / "report.md"
    plots = path.parent / path.stem if markdown else Path(folder) / "plots"
    body, figures = report(folder, plots)
    command = "`groundctl " + " ".join(argv) + "`"
    head = [
        "# groundctl campaign report",
        "",
        f"Generated by {command} on {time.strftime('%Y-%m-%d')}, {_machine()}, Python "
        f"{platform.python_version()}. Do not edit by hand: rerun it.",
        "",
    ]
    images = [f"![{p.stem}]({os.path.relpath(p, path.parent)})" for p in figures]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "\n".join(head + [body] + (["## Plots", "", *images, ""] if images else [])),
        encoding="utf-8",
    )
    return path
