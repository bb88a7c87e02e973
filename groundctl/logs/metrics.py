"""Tracking metrics from a flight's per-tick log (DESIGN 7's JSON fields)."""

from __future__ import annotations

import math

import numpy as np

from groundctl.control.types import Vec


def tracking_metrics(
    t: Vec, position: Vec, reference: Vec, window: tuple[float, float]
) -> dict[str, object]:
    """``rmse_m`` (3-D), ``mae_m`` and ``max_err_m`` per axis over ticks with
    ``window[0] <= t <= window[1]``; ``duration_s`` of the window actually covered."""
    keep = (t >= window[0]) & (t <= window[1]) & np.all(np.isfinite(position), axis=1)
    if not np.any(keep):
        return {
            "rmse_m": math.nan,
            "mae_m": [math.nan] * 3,
            "max_err_m": [math.nan] * 3,
            "duration_s": 0.0,
        }
    error = position[keep] - reference[keep]
    return {
        "rmse_m": float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
        "mae_m": [float(v) for v in np.mean(np.abs(error), axis=0)],
        "max_err_m": [float(v) for v in np.max(np.abs(error), axis=0)],
        "duration_s": float(t[keep][-1] - t[keep][0]),
    }
