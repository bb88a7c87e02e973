"""SIGKILL at random instants: of a process writing a flight log as fast as it can (every
kill lands mid-write), and of `groundctl fly --sim` in flight. Each time ticks.csv reads
back to its last complete row, and that row was written at most 100 ms before the kill
(its `logged_at` is CLOCK_MONOTONIC, the clock this test reads too)."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from groundctl.logs.writer import read_ticks
from tests.e2e.test_faults import _alive, _sim_bridges_of
from tests.e2e.test_fly import HOVER_MISSION
from tests.fuzz.conftest import FIGURES, KILLS

WRITER_KILLS = 20
WRITER = """
import sys
from groundctl.logs.writer import TICK_COLUMNS, FlightLog
log = FlightLog(sys.argv[1], "kill")
print(log.folder, flush=True)
row = [0.1234567] * (len(TICK_COLUMNS) - 1)
k = 0
while True:
    row[0] = k * 0.01
    log.tick(row)
    k += 1
"""


def _loss(folder: Path, killed: float) -> tuple[float, int]:
    ticks = read_ticks(folder)
    rows = len(ticks["t"])
    assert rows > 0
    t = np.array(ticks["t"])
    assert np.all(np.diff(t) > 0)  # every row read back whole and in order
    return killed - ticks["logged_at"][-1], rows


def test_a_log_writer_killed_mid_write_loses_at_most_its_last_row(tmp_path: Path) -> None:
    rng = random.Random(5)
    losses = []
    for k in range(WRITER_KILLS):
        root = tmp_path / f"kill-{k}"
        process = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(root)], stdout=subprocess.PIPE, text=True
        )
        assert process.stdout is not None
        folder = Path(process.stdout.readline().strip())
        time.sleep(rng.uniform(0.05, 0.4))
        process.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        process.wait(5)
        loss, rows = _loss(folder, killed)
        text = (folder / "ticks.csv").read_text()
        losses.append(loss)
        assert loss <= 0.1, f"kill {k}: the last row was written {loss * 1e3:.0f} ms before"
        assert rows >= text.count("\n") - 1  # at most the unfinished line is not a row
        shutil.rmtree(root)
    FIGURES.append(
        f"SIGKILL of a log writer mid-write, {WRITER_KILLS} times: ticks.csv readable each "
        f"time, its last row written at most {max(losses) * 1e6:.0f} µs before the kill"
    )


def test_sigkill_of_groundctl_fly_mid_flight_loses_at_most_100_ms(tmp_path: Path) -> None:
    rng = random.Random(17)
    mission = tmp_path / "hover.toml"
    mission.write_text(HOVER_MISSION.format(name="kill", land_after_hold=1.0))
    losses, gone = [], []
    for k in range(KILLS):
        logs = tmp_path / f"logs-{k}"
        process = subprocess.Popen(
            [sys.executable, "-m", "groundctl.cli", "fly", str(mission), "--sim",
             "--log-dir", str(logs)],
            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 120.0
            while not list(logs.glob("*/ticks.csv")) or _rows(logs) < 50:
                assert time.monotonic() < deadline, "the flight did not start"
                time.sleep(0.1)
            bridges = _sim_bridges_of(process.pid)
            time.sleep(rng.uniform(0.0, 2.0))
            process.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            process.wait(5)
            (folder,) = [p.parent for p in logs.glob("*/ticks.csv")]
            loss, _ = _loss(folder, killed)
            losses.append(loss)
            assert loss <= 0.1, f"kill {k}: the last row was written {loss * 1e3:.0f} ms before"
            while any(_alive(b) for b in bridges) and time.monotonic() - killed < 2.0:
                time.sleep(0.05)
            assert not any(_alive(b) for b in bridges), "sim-bridge outlived groundctl"
            gone.append(time.monotonic() - killed)
        finally:
            if process.poll() is None:
                process.kill()
            for pid in _sim_bridges_of(process.pid):
                os.kill(pid, signal.SIGKILL)
    FIGURES.append(
        f"SIGKILL of `groundctl fly --sim` mid-flight, {KILLS} times at random instants: "
        f"ticks.csv's last row at most {max(losses) * 1e3:.0f} ms before the kill (median "
        f"{np.median(losses) * 1e3:.0f} ms); sim-bridge gone within {max(gone):.2f} s"
    )


def _rows(logs: Path) -> int:
    paths = list(logs.glob("*/ticks.csv"))
    return paths[0].read_text().count("\n") - 1 if paths else 0
