"""Running a campaign: every missing flight as a Ray task (a local Ray on this machine,
loopback only, one worker per core; or an existing cluster by ``address``), results
committed to the store as they finish, a live progress line, a clean stop on Ctrl-C or
SIGTERM; and the same flights in a plain loop, for the scaling measurement."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from groundctl.bench.campaign.flight import fly_row
from groundctl.bench.campaign.spec import Campaign
from groundctl.bench.campaign.store import ResultStore, StoreError
from groundctl.bench.scenarios import Scenario
from groundctl.mission.vehicle_model import VehicleModel

LOCAL_ONLY = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
"""A local Ray as a single-machine instance: its servers bind 127.0.0.1 (Ray otherwise
advertises and listens on the machine's network address), no usage report sent."""
IN_FLIGHT_PER_CPU = 2
"""Tasks queued per CPU: enough that a worker never waits for the driver."""


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise StoreError(
            'campaigns run on Ray: pip install -e ".[campaign]" (make installs it)'
        ) from None
    return ray


@contextmanager
def ray_session(address: str | None, workers: int | None) -> Iterator[Any]:
    """``ray.init`` for the campaign: ``address`` joins a cluster, else a local Ray with
    ``workers`` CPUs (default: every core); shut down on the way out."""
    if address is None:
        os.environ.update(LOCAL_ONLY)
    ray = _ray()
    options: dict[str, Any] = {"include_dashboard": False, "logging_level": "ERROR"}
    if address is None:
        options["num_cpus"] = workers or os.cpu_count() or 1
    else:
        options["address"] = address
    ray.init(**options)
    try:
        yield ray
    finally:
        ray.shutdown()


RETRIES = 3
"""Times Ray flies a flight again whose worker or node died under it (a flight is
deterministic: a retry flies the same flight); an error a flight raises is not retried."""


def _fly_task(
    row: dict[str, Any],
    inputs: tuple[dict[str, Scenario], dict[str, VehicleModel]],
    overrides: dict[str, Any] | None,
) -> dict[str, Any]:
    import ray

    scenarios, vehicles = inputs
    vehicle = vehicles.get(row["vehicle"]) if row.get("vehicle") else None
    result = fly_row(row, scenarios[row["scenario"]], overrides, vehicle)
    node = ray.get_runtime_context().get_node_id()
    result["worker"] = f"{socket.gethostname()}:{node[:12]}:{os.getpid()}"
    return result


def _tune_task(name: str) -> dict[str, Any]:
    from groundctl.bench.tuning import tune

    return tune(name).overrides


@dataclass
class Progress:
    """The live line: done / total, flights per second, ETA, lost so far."""

    name: str
    total: int
    before: int
    stream: TextIO = sys.stderr
    flown: int = 0
    lost: int = 0
    started: float = 0.0
    shown: float = 0.0

    def __post_init__(self) -> None:
        self.started = time.monotonic()
        self.tty = self.stream.isatty()

    def add(self, result: dict[str, Any]) -> None:
        self.flown += 1
        self.lost += bool(result["lost_control"])
        now = time.monotonic()
        step = max(1, self.total // 20)  # a line per 5 % (or 10 s) when not a terminal
        due = (
            now - self.shown >= 0.2
            if self.tty
            else (now - self.shown >= 10.0 or self.done % step == 0)
        )
        if due or self.done == self.total:
            self.shown = now
            self.show(now)

    @property
    def done(self) -> int:
        return self.before + self.flown

    def rate(self, now: float | None = None) -> float:
        elapsed = (now or time.monotonic()) - self.started
        return self.flown / elapsed if elapsed > 0 else 0.0

    def show(self, now: float) -> None:
        rate = self.rate(now)
        left = self.total - self.done
        eta = left / rate if rate > 0 else math.inf
        width = 24
        filled = round(width * self.done / self.total) if self.total else width
        bar = "#" * filled + "-" * (width - filled)
        clock = "--:--" if not math.isfinite(eta) else f"{int(eta // 60)}:{int(eta % 60):02d}"
        line = (
            f"{self.name} [{bar}] {self.done}/{self.total}  {rate:.2f} flights/s  "
            f"ETA {clock}  lost {self.lost}"
        )
        self.stream.write(("\r" + line + " " * 4) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _StopRequest:
    """Ctrl-C or SIGTERM while flights are dispatched, taken as a request: the dispatch
    loop stops at its next turn (within a second), between two commits of the store.
    Left to raise KeyboardInterrupt anywhere, one landing inside Ray's or DuckDB's own
    code was lost under load and the run flew on to the end. A second signal
    interrupts at once."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True


@contextmanager
def _stop_on_signal() -> Iterator[_StopRequest]:
    request = _StopRequest()
    previous = {sig: signal.signal(sig, request) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield request
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def tuned_overrides(
    ray: Any, campaign: Campaign, rows: list[dict[str, Any]], folder: Path
) -> dict[str, dict[str, Any]]:
    """The bounded re-tune of every controller a ``tuned`` row flies, on Ray, kept in
    ``folder/tuned.json`` (a rerun reuses it)."""
    names = sorted({r["controller"] for r in rows if r["gains"] == "tuned"})
    path = folder / "tuned.json"
    known: dict[str, dict[str, Any]] = json.loads(path.read_text()) if path.exists() else {}
    missing = [n for n in names if n not in known]
    if missing:
        task = ray.remote(num_cpus=1, max_retries=0)(_tune_task)
        for name, overrides in zip(
            missing, ray.get([task.remote(n) for n in missing]), strict=True
        ):
            known[name] = overrides
        path.write_text(json.dumps(known, indent=2, sort_keys=True) + "\n")
    return known


def _interleaved(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The arms' flights taken in turn (one of each arm, then the next of each), so that a
    campaign stopped part way has flown every arm alike."""
    arms: dict[int, list[dict[str, Any]]] = {}
    for row in rows:
        arms.setdefault(row["arm"], []).append(row)
    turns = itertools.zip_longest(*arms.values())
    return [row for turn in turns for row in turn if row is not None]


@dataclass(frozen=True)
class RunSummary:
    total: int
    before: int
    flown: int
    lost: int
    seconds: float
    workers: int
    stopped: bool


def run_campaign(
    campaign: Campaign,
    folder: str | Path,
    address: str | None = None,
    workers: int | None = None,
    stream: TextIO = sys.stderr,
    stop_after: int | None = None,
    tell: Callable[[str], None] = print,
) -> RunSummary:
    """Fly every flight of ``campaign`` not yet in the store at ``folder``.
    ``stop_after`` stops (as Ctrl-C does) once that many have been stored this run."""
    _ray()  # before anything is made: without Ray, say how to get it
    folder = Path(folder)
    store = ResultStore(folder)
    try:
        if not store.keep_text(campaign.source, campaign.text):
            tell(
                f"{campaign.source} changed since the last run: flights whose factors and "
                "seed are unchanged count as done"
            )
        rows = campaign.rows()
        done = store.done()
        todo = _interleaved([r for r in rows if r["flight_id"] not in done])
        before = len(rows) - len(todo)
        tell(
            f"campaign {campaign.name}: {len(rows)} flights, {before} stored, "
            f"{len(todo)} to fly → {folder}"
        )
        if not todo:
            return RunSummary(len(rows), before, 0, 0, 0.0, 0, False)
        started = time.time()
        with ray_session(address, workers) as ray, _sigterm_as_interrupt():
            cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
            tell(f"Ray: {cpus} CPUs ({'cluster ' + address if address else 'this machine'})")
            tuned = tuned_overrides(ray, campaign, todo, folder)
            progress = Progress(campaign.name, len(rows), before, stream)
            stopped = True  # until shown otherwise
            store.start_run(cpus, address or "local")
            try:
                with _stop_on_signal() as stop:
                    _dispatch(ray, campaign, todo, tuned, cpus, store, progress, stop_after, stop)
                stopped = progress.flown < len(todo)
            except KeyboardInterrupt:
                pass
            finally:
                progress.close()
                store.end_run(stopped)
            summary = RunSummary(
                len(rows),
                before,
                progress.flown,
                progress.lost,
                time.time() - started,
                cpus,
                stopped,
            )
        if stopped:
            tell(
                f"stopped: {progress.done} of {len(rows)} stored; run the same command again "
                "to fly the rest"
            )
        return summary
    finally:
        store.close()


def _dispatch(
    ray: Any,
    campaign: Campaign,
    todo: list[dict[str, Any]],
    tuned: dict[str, dict[str, Any]],
    cpus: int,
    store: ResultStore,
    progress: Progress,
    stop_after: int | None,
    stop: _StopRequest,
) -> None:
    task = ray.remote(num_cpus=1, max_retries=RETRIES)(_fly_task)
    scenarios = ray.put((campaign.scenarios, campaign.vehicles))
    queue = iter(todo)
    pending: list[Any] = []
    try:
        while not stop.requested:
            while len(pending) < IN_FLIGHT_PER_CPU * cpus:
                row = next(queue, None)
                if row is None:
                    break
                overrides = tuned.get(row["controller"]) if row["gains"] == "tuned" else None
                pending.append(task.remote(row, scenarios, overrides))
            if not pending:
                return
            ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            if not ready:
                continue
            more, pending = ray.wait(pending, num_returns=len(pending), timeout=0)
            results = ray.get(ready + more)
            for result in results:
                if result["gains"] == "tuned":
                    result["overrides"] = json.dumps(
                        tuned.get(result["controller"], {}), sort_keys=True
                    )
            store.add(results)  # committed: a crash from here on loses none of these
            for result in results:
                progress.add(result)
            if stop_after is not None and progress.flown >= stop_after:
                return
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


@dataclass(frozen=True)
class Scaling:
    """Flights per second on the same flights: a plain loop here, Ray with 1 and with 2
    workers (each timed after its workers are warm), and Ray's start-up."""

    flights: int
    serial_per_s: float
    ray_per_s: dict[int, float]
    startup_s: dict[int, float]

    @property
    def ratio(self) -> float:
        return self.ray_per_s[2] / self.ray_per_s[1]

    @property
    def overhead(self) -> float:
        """Ray's extra time per flight with one worker, as a fraction of the loop's."""
        return self.serial_per_s / self.ray_per_s[1] - 1.0


def sample_rows(campaign: Campaign, count: int) -> list[dict[str, Any]]:
    """``count`` flights spread evenly over the campaign (every arm and controller)."""
    rows = campaign.rows()
    step = max(1, len(rows) // count)
    return rows[::step][:count]


def measure_scaling(
    campaign: Campaign, count: int = 40, tell: Callable[[str], None] = print
) -> Scaling:
    """Time the same ``count`` flights serially and on Ray with 1 and 2 workers."""
    rows = sample_rows(campaign, count)
    inputs = (campaign.scenarios, campaign.vehicles)

    def fly(row: dict[str, Any]) -> None:
        vehicle = campaign.vehicles.get(row["vehicle"]) if row.get("vehicle") else None
        fly_row(row, campaign.scenarios[row["scenario"]], None, vehicle)

    fly(rows[0])  # compile, import
    started = time.perf_counter()
    for row in rows:
        fly(row)
    serial = len(rows) / (time.perf_counter() - started)
    tell(f"plain loop: {serial:.3f} flights/s")
    rates: dict[int, float] = {}
    startup: dict[int, float] = {}
    for workers in (1, 2):
        began = time.perf_counter()
        with ray_session(None, workers) as ray:
            task = ray.remote(num_cpus=1, max_retries=0)(_fly_task)
            shared = ray.put(inputs)
            # warm every worker (start, imports, compilation) before the clock starts
            ray.get([task.remote(rows[0], shared, None) for _ in range(2 * workers)])
            startup[workers] = time.perf_counter() - began
            started = time.perf_counter()
            ray.get([task.remote(row, shared, None) for row in rows])
            rates[workers] = len(rows) / (time.perf_counter() - started)
        tell(
            f"Ray, {workers} worker{'s' if workers > 1 else ''}: {rates[workers]:.3f} flights/s "
            f"(start-up {startup[workers]:.1f} s)"
        )
    return Scaling(len(rows), serial, rates, startup)
