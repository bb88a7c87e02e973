"""One PNG per outer scenario, every controller on it: top view of trajectory vs
reference, tracking error over time, and f̂ against the sim's true lumped disturbance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundctl.bench.paper import BenchRun
from groundctl.bench.scenarios import Scenario


def plot_scenarios(
    scenarios: list[Scenario], runs: list[BenchRun], folder: str | Path
) -> list[Path]:
    """Plots of the first seed of the best-tuned gain set flown (tuned, else mission)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for scenario in scenarios:
        mine = [r for r in runs if r.scenario == scenario.name and r.trace is not None]
        if not mine or scenario.kind != "outer":
            continue
        sets = {r.gains for r in mine}
        gains = next(g for g in ("tuned", "mission", "published") if g in sets)
        chosen = [r for r in mine if r.gains == gains and r.seed == mine[0].seed]
        fig, (top, error, f_hat) = plt.subplots(1, 3, figsize=(16, 5))
        reference = chosen[0].trace["reference"]  # type: ignore[index]
        top.plot(reference[:, 1], reference[:, 0], "k--", lw=1.2, label="reference")
        for i, run in enumerate(chosen):
            trace = run.trace
            assert trace is not None
            reading = f" ({run.observer_input})" if gains == "published" else ""
            label = f"{run.label or run.controller}{reading}{' (lost)' if run.lost_control else ''}"
            p = trace["position"]
            top.plot(p[:, 1], p[:, 0], color=f"C{i}", lw=0.9, label=label)
            e = np.linalg.norm(p - trace["reference"], axis=1)
            error.semilogy(trace["t"], np.maximum(e, 1e-4), color=f"C{i}", lw=0.8, label=label)
            if np.any(np.isfinite(trace["f_hat"][:, 0])):
                f_hat.plot(trace["t"], trace["f_hat"][:, 0], color=f"C{i}", lw=0.8, label=label)
        truth = chosen[0].trace["f_true"][:, 0]  # type: ignore[index]
        f_hat.plot(chosen[0].trace["t"], truth, "k", lw=0.6, alpha=0.5, label="true (sim)")  # type: ignore[index]
        top.set(xlabel="east m", ylabel="north m", title="top view")
        top.set_aspect("equal", adjustable="datalim")
        error.set(xlabel="s", ylabel="|position error| m", title="tracking error")
        f_hat.set(xlabel="s", ylabel="m/s²", title="f̂ along x vs the true lumped disturbance")
        f_hat.set_ylim(-3, 3)
        for ax in (top, error, f_hat):
            ax.grid(alpha=0.3)
        top.legend(fontsize=8)
        fig.suptitle(f"{scenario.name}: {scenario.mission.description} ({gains} gains)")
        fig.tight_layout()
        path = out / f"{scenario.name}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written
