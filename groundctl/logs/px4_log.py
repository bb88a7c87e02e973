"""PX4's own flight log (ULog) beside groundctl's: the clock that maps PX4's boot time
onto the machine's CLOCK_MONOTONIC (ticks.csv's), and ``px4.csv``, PX4's attitude
estimate, attitude setpoint and local position on that clock and in mission time.

The clock: every LOCAL_POSITION_NED carries PX4's ``time_boot_ms``; its arrival minus
that time is the clocks' offset plus the link's delay, so the least-delayed messages (the
lower envelope) trace the offset — to within the fastest delivery (below a millisecond in
loopback) and the field's millisecond — and its drift.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.control.rotations import euler_from_quat

PX4_COLUMNS = [
    "time", "t", "roll", "pitch", "yaw", "sp_roll", "sp_pitch", "sp_yaw", "sp_thrust",
    "north", "east", "down",
]  # fmt: skip
"""px4.csv: CLOCK_MONOTONIC s and mission time s of each vehicle_attitude sample, PX4's
attitude estimate (rad), its newest attitude setpoint then (rad; thrust as a fraction of
the maximum, up positive) and its newest local position (NED m)."""


ENVELOPE_WINDOW = 0.5
"""s of PX4's boot time per window whose least-delayed message is one point of the map."""


@dataclass
class BootClock:
    """PX4's boot time → this machine's monotonic clock, through the least-delayed
    message of each :data:`ENVELOPE_WINDOW`, linearly between them: PX4 SITL's clock
    (lockstep with its simulator) runs about 1 % slow, slower still when the machine is
    loaded; a vehicle's runs at a steady rate."""

    arrivals: list[tuple[float, float]] = field(default_factory=list)
    """(boot s, arrival − boot s) of every message."""

    def add(self, arrival: float, boot_s: float) -> None:
        """A message that left PX4 at ``boot_s`` (its boot clock) arrived at ``arrival``."""
        self.arrivals.append((boot_s, arrival - boot_s))

    def save(self, path: Path) -> None:
        """The pairs as CSV (``boot``, ``offset``): the alignment can be redone."""
        np.savetxt(path, np.asarray(self.arrivals).reshape(-1, 2), delimiter=",",
                   header="boot,offset", comments="", fmt="%.6f")  # fmt: skip

    def envelope(self) -> tuple[np.ndarray, np.ndarray]:
        """The lower envelope's points: (boot s, offset s)."""
        data = np.asarray(self.arrivals).reshape(-1, 2)
        if len(data) == 0:
            return np.zeros(0), np.zeros(0)
        windows = np.floor((data[:, 0] - data[0, 0]) / ENVELOPE_WINDOW)
        picks = [np.flatnonzero(windows == w)[np.argmin(data[windows == w, 1])]
                 for w in np.unique(windows)]  # fmt: skip
        return data[picks, 0], data[picks, 1]

    def to_monotonic(self, boot_s: np.ndarray) -> np.ndarray:
        """CLOCK_MONOTONIC s of PX4 boot times ``boot_s`` (NaN: nothing heard)."""
        boots, offsets = self.envelope()
        if len(boots) == 0:
            return np.full(np.shape(boot_s), np.nan)
        result: np.ndarray = boot_s + np.interp(boot_s, boots, offsets)
        return result

    def record(self) -> dict[str, Any]:
        """The map's points, the messages they are from, the clocks' drift over them and
        the median delay of a message above the envelope."""
        boots, offsets = self.envelope()
        if len(boots) == 0:
            return {"samples": 0}
        data = np.asarray(self.arrivals)
        above = data[:, 1] - np.interp(data[:, 0], boots, offsets)
        span = float(boots[-1] - boots[0])
        drift = float(offsets[-1] - offsets[0]) / span if span > 0 else math.nan
        return {"points": len(boots), "samples": len(data), "drift": drift,
                "median_delay_above_envelope_s": float(np.median(above))}  # fmt: skip


def _topic(ulog: Any, name: str) -> dict[str, np.ndarray] | None:
    found = [d for d in ulog.data_list if d.name == name and d.multi_id == 0]
    return found[0].data if found else None


def _newest(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Index of the newest of ``times`` at or before each of ``at`` (-1: none yet)."""
    return np.searchsorted(times, at, side="right") - 1


def align(ulog_path: Path, clock: BootClock, began: float, out: Path) -> int:
    """Write ``out`` (:data:`PX4_COLUMNS`) from the ULog at ``ulog_path``: one row per
    vehicle_attitude sample, its time mapped by ``clock``, mission time from ``began``
    (CLOCK_MONOTONIC at mission time 0). Returns the rows written."""
    from pyulog import ULog

    ulog = ULog(str(ulog_path), ["vehicle_attitude", "vehicle_attitude_setpoint",
                                 "vehicle_local_position"])  # fmt: skip
    attitude = _topic(ulog, "vehicle_attitude")
    if attitude is None:
        raise ValueError(f"{ulog_path}: no vehicle_attitude in the log")
    stamps = attitude["timestamp"] * 1e-6
    times = clock.to_monotonic(stamps)
    setpoint = _topic(ulog, "vehicle_attitude_setpoint")
    position = _topic(ulog, "vehicle_local_position")
    sp_index = _newest(setpoint["timestamp"] * 1e-6, stamps) if setpoint else None
    pos_index = _newest(position["timestamp"] * 1e-6, stamps) if position else None
    with out.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(PX4_COLUMNS)
        for i, time in enumerate(times):
            q = [attitude[f"q[{k}]"][i] for k in range(4)]
            row = [time, time - began, *euler_from_quat(np.array(q))]
            if sp_index is not None and sp_index[i] >= 0 and setpoint is not None:
                j = sp_index[i]
                q_d = np.array([setpoint[f"q_d[{k}]"][j] for k in range(4)])
                row += [*euler_from_quat(q_d), -float(setpoint["thrust_body[2]"][j])]
            else:
                row += [math.nan] * 4
            if pos_index is not None and pos_index[i] >= 0 and position is not None:
                j = pos_index[i]
                row += [float(position[axis][j]) for axis in ("x", "y", "z")]
            else:
                row += [math.nan] * 3
            writer.writerow([f"{v:.6f}" for v in row])
    return len(stamps)


def read_px4(path: Path) -> dict[str, np.ndarray]:
    """px4.csv's columns."""
    rows = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(rows[name]) for name in PX4_COLUMNS}
