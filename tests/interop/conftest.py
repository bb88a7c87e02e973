"""Flights on real PX4 firmware: PX4 SITL with its SIH simulator in a mocap lab
(``sim-bridge px4-lab``), flown by ``groundctl`` as a user runs it.

Run by ``make interop`` with ``PX4_SITL_ROOTFS`` pointing at a build
(``shared/px4-sitl/README.md``); never part of ``make test``. Every test starts and
stops its own PX4 instance (``-i N``, a fresh working folder, ports of its own).
``INTEROP_FLIGHTS`` (default 5) sets how many flights each configuration gets. At the
end one table of every flight's result is printed and written to ``docs/interop.md``.
"""

from __future__ import annotations

import itertools
import json
import os
import platform
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from groundctl.runtime.session import free_udp_ports

ROOT = Path(__file__).resolve().parents[2]
ROOTFS = os.environ.get("PX4_SITL_ROOTFS", "")
FLIGHTS = int(os.environ.get("INTEROP_FLIGHTS", "5"))
PX4_MODEL = ROOT / "missions" / "vehicles" / "px4-sih.toml"
if not ROOTFS or not (Path(ROOTFS).parent / "bin" / "px4").is_file():
    raise pytest.UsageError(
        "tests/interop flies real PX4 SITL: build it (shared/px4-sitl/README.md) and set "
        f"PX4_SITL_ROOTFS to its rootfs folder (got {ROOTFS!r})"
    )
_instances = itertools.cycle(range(1, 10))


@dataclass
class Lab:
    """One PX4 SITL instance with the mocap lab around it."""

    instance: int
    connect: str
    mocap: str
    process: subprocess.Popen[bytes]
    log: Path

    def px4(self, *command: str) -> str:
        """A PX4 shell command on this instance (``param set SIH_MASS 1.3``)."""
        binary = Path(ROOTFS).parent / "bin" / f"px4-{command[0]}"
        result = subprocess.run([str(binary), "--instance", str(self.instance), *command[1:]],
                                capture_output=True, timeout=20, check=False)  # fmt: skip
        return (result.stdout + result.stderr).decode(errors="replace")


def start_lab(folder: Path, ekf: str = "vision", extra: tuple[str, ...] = ()) -> Lab:
    instance = next(_instances)
    command, data = free_udp_ports(2)
    log = folder / f"px4-lab-{instance}.log"
    args = [
        sys.executable, "-m", "sim_bridge.cli", "px4-lab", "--rootfs", ROOTFS,
        "--instance", str(instance), "--mocap", f"natnet://127.0.0.1:{command}",
        "--mocap-data-port", str(data), "--ekf", ekf, "--px4-log", str(folder / "px4.log"),
        *extra,
    ]  # fmt: skip
    with log.open("wb") as out:
        process = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
    deadline = time.monotonic() + 90.0
    while "(started)" not in log.read_text(errors="replace"):
        if process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            raise AssertionError(f"px4-lab did not start:\n{log.read_text(errors='replace')}")
        time.sleep(0.2)
    return Lab(instance, f"udpin://127.0.0.1:{14540 + instance}",
               f"natnet://127.0.0.1:{command}", process, log)  # fmt: skip


def stop_lab(lab: Lab) -> None:
    lab.process.send_signal(signal.SIGTERM)
    try:
        lab.process.wait(30)
    except subprocess.TimeoutExpired:
        lab.process.kill()


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[Lab]:
    """A PX4 SITL mocap lab of this test's own."""
    started = start_lab(tmp_path)
    try:
        yield started
    finally:
        stop_lab(started)


@pytest.fixture
def gps_lab(tmp_path: Path) -> Iterator[Lab]:
    """PX4 SITL on its stock GPS-based EKF2 (no vision): a vehicle not yet set up for the lab."""
    started = start_lab(tmp_path, ekf="gps")
    try:
        yield started
    finally:
        stop_lab(started)


@dataclass
class Flight:
    configuration: str
    controller: str
    pose_source: str
    disturbance: str
    returncode: int
    metrics: dict[str, Any] = field(default_factory=dict)
    output: str = ""

    @property
    def rmse(self) -> float:
        return float(self.metrics.get("rmse_m", float("nan")))

    @property
    def completed(self) -> bool:
        return bool(self.metrics.get("completed", False))

    @property
    def yielded(self) -> bool:
        """Taken by another source mid-flight (as the test meant): not a loss of control."""
        return bool(self.metrics.get("yielded", False))

    @property
    def refused(self) -> bool:
        """Refused before arming (by the stability check): it never flew."""
        return not self.metrics and "Refused before arming" in self.output

    @property
    def reason(self) -> str:
        if self.refused:
            return "refused before arming (stability check)"
        return str(self.metrics.get("reason", f"exit {self.returncode}"))


RESULTS: list[Flight] = []


def fly(
    lab: Lab,
    folder: Path,
    controller: str,
    configuration: str,
    disturbance: str = "none",
    pose_source: str = "mocap",
    mission: Path = ROOT / "missions" / "circle.toml",
    model: Path | None = PX4_MODEL,
    on_line: Callable[[str], None] | None = None,
    extra: tuple[str, ...] = (),
) -> Flight:
    """``groundctl fly`` against the lab as a user runs it; the flight is recorded."""
    report = folder / f"{controller}-{len(RESULTS)}.json"
    args = [
        sys.executable, "-m", "groundctl.cli", "fly", str(mission), "--controller", controller,
        "--connect", lab.connect, "--mocap", lab.mocap, "--position-source", pose_source,
        "--log-dir", str(folder / "logs"), "--json", str(report), *extra,
    ]  # fmt: skip
    if model is not None:
        args += ["--model", str(model)]
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=ROOT,
                               text=True)  # fmt: skip
    lines = []
    assert process.stdout is not None
    for line in process.stdout:
        lines.append(line)
        if on_line is not None:
            on_line(line)
    process.wait(timeout=300)
    metrics = json.loads(report.read_text())[0] if report.exists() else {}
    flight = Flight(configuration, controller, pose_source, disturbance, process.returncode,
                    metrics, "".join(lines))  # fmt: skip
    RESULTS.append(flight)
    return flight


def results_table() -> str:
    """One row per configuration: controller, pose source, disturbance, flights, RMSE
    (mean, worst) on the pose flown and, beside a telemetry pose, against mocap; lost
    control, reasons."""
    rows = [
        "| configuration | controller | pose source | disturbance | flights | RMSE m mean (worst) "
        "| predicted p50 | against mocap | lost control | result |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    groups: dict[tuple[str, str], list[Flight]] = {}
    for f in RESULTS:
        groups.setdefault((f.configuration, f.controller), []).append(f)
    for (configuration, controller), flights in groups.items():
        done = [f.rmse for f in flights if f.completed]
        rmse = f"{sum(done) / len(done):.4f} ({max(done):.4f})" if done else "—"
        seen = [f.metrics["witness_rmse_m"] for f in flights
                if f.completed and "witness_rmse_m" in f.metrics]  # fmt: skip
        witness = f"{sum(seen) / len(seen):.4f} ({max(seen):.4f})" if seen else "—"
        ahead = [f.metrics["preflight_rmse_p50_m"] for f in flights
                 if "preflight_rmse_p50_m" in f.metrics]  # fmt: skip
        predicted = f"{sum(ahead) / len(ahead):.4f}" if ahead else "—"
        lost = sum(1 for f in flights if not (f.completed or f.refused or f.yielded))
        reasons = sorted({f.reason for f in flights if not f.completed}) or ["completed"]
        first = flights[0]
        rows.append(f"| {configuration} | {controller} | {first.pose_source} | "
                    f"{first.disturbance} | {len(flights)} | {rmse} | {predicted} | {witness} | "
                    f"{lost} of {len(flights)} | "
                    f"{'; '.join(reasons)} |")  # fmt: skip
    return "\n".join(rows)


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not RESULTS:
        return
    table = results_table()
    terminalreporter.write_sep("=", "PX4 SITL flights")
    terminalreporter.write_line(table)
    header = (
        "# Flying real PX4: PX4 SITL (SIH) in a mocap lab\n\n"
        f"Generated by `make interop` on {platform.node()} ({platform.machine()}, "
        f"{os.cpu_count()} cores), {time.strftime('%Y-%m-%d %H:%M')}: PX4 SITL built from "
        "shared/px4-sitl (PX4 a70a558, SIH quadrotor X), `sim-bridge px4-lab` serving SIH's "
        f"ground truth as 120 Hz NatNet, `groundctl fly missions/circle.toml` (the "
        "trajectory rows: `missions/figure8.toml`, `lemniscate.toml`, `saddle.toml` with "
        f"`--preflight`), {FLIGHTS} flight(s) per row. RMSE over the tracking window; "
        "predicted p50: the preflight's median RMSE over 40 lockstep flights on the vehicle "
        "file's identified loop with its uncertainty, before the flight; lost control = the "
        "guard held and landed; a flight refused before arming, or taken over by another "
        "station as its test means, is not counted as lost.\n\n"
    )
    mode = os.environ.get("INTEROP_DOCS", "1")  # 0: a part of the suite, not the page
    page = ROOT / "docs" / "interop.md"
    if mode == "merge" and page.exists():  # this run's rows replace theirs, the rest stay
        table = merged(page.read_text(encoding="utf-8"), table, time.strftime("%Y-%m-%d %H:%M"))
    if mode != "0":
        page.write_text(header + table + "\n", encoding="utf-8")


def merged(page: str, table: str, when: str) -> str:
    """``table``'s rows in place of the page's for the same configuration and controller,
    marked as flown again at ``when``; the page's other rows kept as they were."""

    def key(row: str) -> tuple[str, str]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        return cells[0], cells[1]

    fresh = {key(row): row for row in table.splitlines()[2:]}
    out = table.splitlines()[:2]
    for row in page.splitlines():
        if not row.startswith("| ") or row.startswith("| configuration") or row.startswith("|---"):
            continue
        again = fresh.pop(key(row), None)
        out.append(row if again is None else again.rstrip(" |") + f" (flown again {when}) |")
    out += [row.rstrip(" |") + f" (flown {when}) |" for row in fresh.values()]
    return "\n".join(out)
