"""A flight's log folder, written as it happens: ``ticks.csv`` (one row per control
tick, flushed every tick, so a crash or Ctrl-C loses at most the row being written),
``events.log`` (guard events, ACKs, mode changes, STATUSTEXT), then ``metrics.json``
at the end. Readable up to the last complete line whatever happened."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any

TICK_COLUMNS = [
    "t", "mocap_age", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw",
    "ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz",
    "fhat_x", "fhat_y", "fhat_z", "sp_roll", "sp_pitch", "sp_yaw", "sp_thrust",
    "tilt_limited", "thrust_limited", "tick_late", "step_us",
]  # fmt: skip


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
        self._csv.writerow(f"{v:.6g}" if isinstance(v, float) else v for v in values)
        self._ticks.flush()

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


def read_ticks(folder: Path) -> dict[str, list[float]]:
    """Columns of ``ticks.csv`` as floats (a truncated last line is skipped)."""
    columns: dict[str, list[float]] = {name: [] for name in TICK_COLUMNS}
    with (Path(folder) / "ticks.csv").open(encoding="utf-8") as f:
        reader = csv.reader(f)
        next(reader)
        for row in reader:
            if len(row) != len(TICK_COLUMNS):
                continue
            try:
                values = [float(v) for v in row]
            except ValueError:
                continue
            for name, value in zip(TICK_COLUMNS, values, strict=True):
                columns[name].append(value)
    return columns
