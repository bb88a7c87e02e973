"""Tracking metrics from a flight's per-tick log (DESIGN 7's JSON fields)."""

from __future__ import annotations

import math

import numpy as np

from groundctl.control.types import Vec


def tracking_metrics(
    t: Vec, position: Vec, reference: Vec, window: tuple[float, float]
) -> dict[str, object]:
    """``rmse_m`` (3-D), ``rmse_axes_m``, ``mae_m`` and ``max_err_m`` per axis over ticks with
    ``window[0] <= t <= window[1]``; ``duration_s`` of the window actually covered."""
    keep = (t >= window[0]) & (t <= window[1]) & np.all(np.isfinite(position), axis=1)
    if not np.any(keep):
        return {
            "rmse_m": math.nan,
            "rmse_axes_m": [math.nan] * 3,
            "mae_m": [math.nan] * 3,
            "max_err_m": [math.nan] * 3,
            "duration_s": 0.0,
        }
    error = position[keep] - reference[keep]
    return {
        "rmse_m": float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
        "rmse_axes_m": [float(v) for v in np.sqrt(np.mean(error**2, axis=0))],
        "mae_m": [float(v) for v in np.mean(np.abs(error), axis=0)],
        "max_err_m": [float(v) for v in np.max(np.abs(error), axis=0)],
        "duration_s": float(t[keep][-1] - t[keep][0]),
    }


def flight_metrics(
    ticks: dict[str, Vec], window: tuple[float, float], period: float
) -> dict[str, object]:
    """Tracking metrics over ``window`` (s of mission time) plus the control loop's
    timing (``tick_late``: how late each tick ran, s), the pose stream's age and rate, and
    the latency from a pose's arrival to its setpoint's hand-off to MAVSDK and on to the
    vehicle (where it reported receipt), all recomputable from ``ticks.csv``. Ticks on
    which the guard tripped carry no setpoint and are left out of the tracking figures."""
    t = np.asarray(ticks["t"])
    flown = np.asarray(ticks["guard_tripped"]) < 0.5 if len(t) else np.zeros(0, bool)
    position = np.column_stack([ticks["x"], ticks["y"], ticks["z"]])[flown]
    reference = np.column_stack([ticks["ref_x"], ticks["ref_y"], ticks["ref_z"]])[flown]
    metrics = tracking_metrics(t[flown], position, reference, window)
    late = np.asarray(ticks["tick_late"])[flown]
    age = np.asarray(ticks["mocap_age"])[flown]
    rate = np.asarray(ticks["mocap_rate"])[flown]

    def percentile(values: Vec, q: float, scale: float = 1e3) -> float:
        return float(np.percentile(values, q) * scale) if len(values) else math.nan

    def column(name: str) -> Vec:
        values = ticks.get(name)
        return np.full(len(t), np.nan) if values is None else np.asarray(values, dtype=float)

    handoff = column("setpoint_handoff")[flown]
    to_setpoint = handoff - column("pose_arrival")[flown]
    to_vehicle = column("vehicle_received")[flown] - handoff
    to_setpoint, to_vehicle = (
        to_setpoint[np.isfinite(to_setpoint)],
        to_vehicle[np.isfinite(to_vehicle)],
    )
    metrics |= {
        "window_s": [float(window[0]), float(window[1])],
        "mocap_to_setpoint_p50_ms": percentile(to_setpoint, 50),
        "mocap_to_setpoint_p99_ms": percentile(to_setpoint, 99),
        "setpoint_to_vehicle_p50_ms": percentile(to_vehicle, 50),
        "setpoint_to_vehicle_p99_ms": percentile(to_vehicle, 99),
        "setpoints_received": len(to_vehicle),
        "ticks": len(late),
        "loop_late_p50_ms": percentile(late, 50),
        "loop_late_p99_ms": percentile(late, 99),
        "loop_late_max_ms": percentile(late, 100),
        "loop_overruns": int(np.sum(late > period)),
        "mocap_age_p50_ms": percentile(age, 50),
        "mocap_age_p99_ms": percentile(age, 99),
        "mocap_rate_hz": percentile(rate, 50, 1.0),
    }
    return metrics
