"""Writes the trajectory files the shipped missions fly (run from the project's root:
``.venv/bin/python missions/trajectories/make.py``); each file's header says its formula.

- ``lemniscate.csv``: sampled, positions only (groundctl differentiates a cubic spline
  through them): Bernoulli's lemniscate ``x = a cos s / (1 + sin² s)``,
  ``y = a sin s cos s / (1 + sin² s)`` (NED, a = 1.2 m, 1 m up), two laps, the parameter
  ``s`` following a rest-to-rest quintic over 40 s, sampled at 20 Hz.
- ``saddle-enu.csv``: uav_trajectories' polynomials, Crazyswarm's frame (x east, y north,
  z up): an ellipse ``x = 1.2 (cos θ − 1)``, ``y = 0.8 sin θ`` rising and falling
  ``z = 1 + 0.25 sin 2θ``, two laps, ``θ`` a rest-to-rest quintic over 30 s; degree-7
  pieces of 0.5 s matching position and three derivatives at every break; yaw π/2
  (facing y, north).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from groundctl.mission.trajectory_file import hermite_pieces, polynomial_csv

HERE = Path(__file__).resolve().parent


def quintic_phase(t: np.ndarray, total: float, span: float) -> np.ndarray:
    s = np.clip(t / total, 0.0, 1.0)
    return span * (10 * s**3 - 15 * s**4 + 6 * s**5)


def lemniscate(t: np.ndarray) -> np.ndarray:
    s = quintic_phase(t, 40.0, 4 * math.pi) + math.pi / 2  # start at the crossing
    a, d = 1.2, 1 + np.sin(s) ** 2
    return np.column_stack([a * np.cos(s) / d, a * np.sin(s) * np.cos(s) / d,
                            -1.0 + 0 * s])  # fmt: skip


def saddle(t: np.ndarray) -> np.ndarray:
    theta = quintic_phase(t, 30.0, 4 * math.pi)
    return np.column_stack(
        [
            1.2 * (np.cos(theta) - 1),
            0.8 * np.sin(theta),
            1.0 + 0.25 * np.sin(2 * theta),
            math.pi / 2 + 0 * theta,
        ]
    )  # fmt: skip  (yaw: facing north)


def derivatives(curve, t: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """Value and three derivatives (central differences, h⁴-accurate), samples × 4 × axes."""
    f = [curve(t + k * h) for k in (-3, -2, -1, 0, 1, 2, 3)]
    d1 = (f[1] - 8 * f[2] + 8 * f[4] - f[5]) / (12 * h)
    d2 = (-f[1] + 16 * f[2] - 30 * f[3] + 16 * f[4] - f[5]) / (12 * h**2)
    d3 = (-f[0] + 8 * f[1] - 13 * f[2] + 13 * f[4] - 8 * f[5] + f[6]) / (8 * h**3)
    return np.stack([f[3], d1, d2, d3], axis=1)


def main() -> None:
    t = np.arange(0.0, 40.0 + 1e-9, 0.05)
    p = lemniscate(t)
    doc = (__doc__ or "").split("- ``lemniscate.csv``: ")[1].split("- ``saddle")[0]
    lines = ["# " + line.strip() for line in doc.strip().splitlines()]
    lines += ["# written by missions/trajectories/make.py", "t,north,east,down"]
    lines += [f"{a:.2f},{n:.6f},{e:.6f},{d:.6f}" for a, (n, e, d) in zip(t, p, strict=True)]
    (HERE / "lemniscate.csv").write_text("\n".join(lines) + "\n")

    breaks = np.arange(0.0, 30.0 + 1e-9, 0.5)
    pieces = hermite_pieces(breaks, derivatives(saddle, breaks))
    doc = (__doc__ or "").split("- ``saddle-enu.csv``: ")[1]
    header = "".join("# " + line.strip() + "\n" for line in doc.strip().splitlines())
    text = polynomial_csv(np.diff(breaks), pieces)
    (HERE / "saddle-enu.csv").write_text(header + "# written by missions/trajectories/make.py\n"
                                         + text)  # fmt: skip


if __name__ == "__main__":
    main()
