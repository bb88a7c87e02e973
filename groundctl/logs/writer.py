"""A flight's log folder, written as it happens: ``ticks.csv`` (one row per control
tick, flushed every tick, so a crash, Ctrl-C or SIGKILL loses at most the row being
written), ``telemetry.csv`` (the vehicle's own view, flushed every 0.1 s), ``events.log``
(guard events, ACKs, mode changes, STATUSTEXT), ``mission.toml`` and ``config.json``
at the start, ``metrics.json`` and the plots at the end. Readable up to the last
complete line whatever happened."""

from __future__ import annotations

import csv
import json
import threading
import time
from pathlib import Path
from typing import Any

TICK_COLUMNS = [
    "t", "mocap_age", "mocap_rate", "mocap_valid", "x", "y", "z", "vx", "vy", "vz",
    "roll", "pitch", "yaw",
    "ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz", "ref_ax", "ref_ay", "ref_az",
    "err_x", "err_y", "err_z",
    "fhat_x", "fhat_y", "fhat_z", "acc_cmd_x", "acc_cmd_y", "acc_cmd_z",
    "vref_x", "vref_y", "vref_z",
    "sp_roll", "sp_pitch", "sp_yaw", "sp_thrust", "tilt_limited", "thrust_limited",
    "tick_late", "step_us", "guard_tripped", "vehicle_roll", "vehicle_pitch", "pose_latency",
    "step_dt", "pose_arrival", "setpoint_handoff", "vehicle_received", "logged_at",
]  # fmt: skip
"""Per tick: mission time (s), mocap sample age (s), rate (Hz) and validity, estimate
(NED m, m/s; Euler rad), reference and its derivatives, error, controller internals
(f̂, feedback acceleration, velocity reference), the sent setpoint (rad, normalised
thrust) and its clamps, how late the tick ran (s), the controller's step cost (µs),
whether the guard tripped on this tick, the autopilot's own roll and pitch (rad, NaN
when none is fresh) and the pose's source latency (exposure → transmit, s, NaN when the
protocol does not say), the step the controller took (s: the measured pose interval when
it ticks on mocap), and four CLOCK_MONOTONIC times (s; the same clock for every process on
the machine): when the pose arrived, when its setpoint was handed to MAVSDK, when the
vehicle read it off its socket (sim-bridge's receipt in loopback, NaN otherwise) and when
the row was written (so a crash's loss can be measured from outside)."""


class FlightLog:
    def __init__(self, root: Path, name: str) -> None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.folder = Path(root) / f"{stamp}-{name}"
        suffix = 1
        while self.folder.exists():
            suffix += 1
            self.folder = Path(root) / f"{stamp}-{name}-{suffix}"
        self.folder.mkdir(parents=True)
        self._ticks = (self.folder / "ticks.csv").open("w", newline="", encoding="utf-8")
        self._csv = csv.writer(self._ticks)
        self._csv.writerow(TICK_COLUMNS)
        self._events = (self.folder / "events.log").open("w", encoding="utf-8")
        self.started = time.monotonic()

    def tick(self, values: list[float]) -> None:
        row = [f"{v:.6g}" if isinstance(v, float) else v for v in values]
        self._csv.writerow([*row, f"{time.monotonic():.6f}"])
        self._ticks.flush()

    def write_text(self, name: str, text: str) -> Path:
        path = self.folder / name
        path.write_text(text, encoding="utf-8")
        return path

    def event(self, text: str) -> None:
        self._events.write(f"{time.monotonic() - self.started:9.3f} {text}\n")
        self._events.flush()

    def write_json(self, name: str, data: dict[str, Any]) -> Path:
        path = self.folder / name
        path.write_text(json.dumps(data, indent=2), encoding="utf-8")
        return path

    def close(self) -> None:
        self._ticks.close()
        self._events.close()


class CsvStream:
    """A CSV file written row by row from any thread, flushed at most every ``flush_every``
    seconds (telemetry arrives at 30–50 Hz from MAVSDK's thread)."""

    def __init__(self, path: Path, columns: list[str], flush_every: float = 0.1) -> None:
        self._file = Path(path).open("w", newline="", encoding="utf-8")  # noqa: SIM115
        self._csv = csv.writer(self._file)
        self._csv.writerow(columns)
        self._lock = threading.Lock()
        self._flush_every = flush_every
        self._flushed = time.monotonic()

    def row(self, values: list[object]) -> None:
        with self._lock:
            if self._file.closed:
                return
            self._csv.writerow(f"{v:.6g}" if isinstance(v, float) else v for v in values)
            now = time.monotonic()
            if now - self._flushed >= self._flush_every:
                self._file.flush()
                self._flushed = now

    def close(self) -> None:
        with self._lock:
            self._file.close()


def read_ticks(folder: Path) -> dict[str, list[float]]:
    """Columns of ``ticks.csv`` as floats (a last line without its newline, cut short by
    a crash, is skipped)."""
    columns: dict[str, list[float]] = {name: [] for name in TICK_COLUMNS}
    text = (Path(folder) / "ticks.csv").read_text(encoding="utf-8", errors="replace")
    complete = text[: text.rfind("\n") + 1]
    for row in csv.reader(complete.splitlines()[1:]):
        if len(row) != len(TICK_COLUMNS):
            continue
        try:
            values = [float(v) for v in row]
        except ValueError:
            continue
        for name, value in zip(TICK_COLUMNS, values, strict=True):
            columns[name].append(value)
    return columns
