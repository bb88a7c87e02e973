"""PNG plots of a flight, drawn from its per-tick log alone (so they can be redrawn
from any log folder): trajectory vs reference (3-D and top view), error per axis, f̂ per
axis, and where PX4's own log was downloaded (px4.csv), groundctl's attitude setpoint
beside PX4's setpoint and estimate."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from groundctl.logs.writer import read_ticks

AXES = ("x (north)", "y (east)", "z (down)")


def plot_flight(folder: Path, title: str, window: tuple[float, float] | None = None) -> list[Path]:
    """Write ``trajectory.png``, ``error.png`` and ``f_hat.png`` into ``folder``; the
    tracking ``window`` (s) is shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ticks = {k: np.asarray(v) for k, v in read_ticks(folder).items()}
    t = ticks["t"]
    position = np.column_stack([ticks["x"], ticks["y"], ticks["z"]])
    reference = np.column_stack([ticks["ref_x"], ticks["ref_y"], ticks["ref_z"]])
    f_hat = np.column_stack([ticks["fhat_x"], ticks["fhat_y"], ticks["fhat_z"]])
    written = []

    fig = plt.figure(figsize=(11, 5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    # NED on screen as north, east, up
    ax3.plot(reference[:, 0], reference[:, 1], -reference[:, 2], "k--", lw=1, label="reference")
    ax3.plot(position[:, 0], position[:, 1], -position[:, 2], "C0", lw=1.2, label="flown")
    ax3.set_xlabel("north m")
    ax3.set_ylabel("east m")
    ax3.set_zlabel("up m")
    ax3.legend(loc="upper left")
    top = fig.add_subplot(1, 2, 2)
    top.plot(reference[:, 1], reference[:, 0], "k--", lw=1, label="reference")
    top.plot(position[:, 1], position[:, 0], "C0", lw=1.2, label="flown")
    top.set_xlabel("east m")
    top.set_ylabel("north m")
    top.set_aspect("equal", adjustable="datalim")
    top.set_title("top view")
    top.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    written.append(_save(fig, folder / "trajectory.png"))

    for name, data, unit in (
        ("error", position - reference, "m"),
        ("f_hat", f_hat, "m/s²"),
    ):
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 6.5))
        for i, ax in enumerate(axes):
            ax.plot(t, data[:, i], lw=1)
            ax.set_ylabel(f"{AXES[i]}\n{unit}")
            ax.grid(alpha=0.3)
            if window is not None:
                ax.axvspan(*window, color="C2", alpha=0.08)
        axes[-1].set_xlabel("mission time s")
        label = "position error" if name == "error" else "f̂: estimated lumped disturbance"
        axes[0].set_title(f"{title}: {label}")
        fig.tight_layout()
        written.append(_save(fig, folder / f"{name}.png"))
    if (folder / "px4.csv").exists():
        written.append(_attitude(plt, folder, title, ticks, window))
    plt.close("all")
    return written


def _attitude(
    plt: Any, folder: Path, title: str, ticks: dict[str, Any], window: tuple[float, float] | None
) -> Path:
    """``attitude.png``: roll and pitch as groundctl sent them, as PX4 took them (its
    attitude setpoint) and as PX4 estimated them, on the one clock."""
    from groundctl.logs.px4_log import read_px4

    px4 = read_px4(folder / "px4.csv")
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 5.5))
    for ax, angle in zip(axes, ("roll", "pitch"), strict=True):
        ax.plot(ticks["t"], np.degrees(ticks[f"sp_{angle}"]), "C0", lw=1, label="groundctl sent")
        ax.plot(px4["t"], np.degrees(px4[f"sp_{angle}"]), "C1--", lw=1, label="PX4 setpoint")
        ax.plot(px4["t"], np.degrees(px4[angle]), "C2", lw=1, label="PX4 estimate")
        ax.set_ylabel(f"{angle} °")
        ax.grid(alpha=0.3)
        if window is not None:
            ax.axvspan(*window, color="C2", alpha=0.08)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("mission time s")
    axes[0].set_title(f"{title}: attitude, groundctl's and PX4's own log")
    fig.tight_layout()
    return _save(fig, folder / "attitude.png")


def _save(fig: object, path: Path) -> Path:
    fig.savefig(path, dpi=90)  # type: ignore[attr-defined]
    return path
