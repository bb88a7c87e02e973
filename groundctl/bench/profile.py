"""Where a lockstep flight's time goes: ``groundctl profile`` (docs/performance.md).

A flight is flown with the callables of each part wrapped in a timer that keeps
exclusive wall time (a part called from another is taken out of its caller's), so the
parts add up to the flight: the compiled kernel (physics and inner loop, with what rides
in it), the simulator's Python around it, mocap sampling, sim-bridge's PX4, the flight
core, the controller, logging, and the lockstep loop itself (what is left). The timer's
own cost, measured on an empty function, is taken off each call. Results are µs of wall
per simulated second, one flight per case after a warm-up, on one core; a run is kept
as a column of ``docs/performance.json`` under a label (the change it measures), so the
document shows every step before and after.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PARTS: dict[str, tuple[str, ...]] = {
    "physics + inner loop (compiled)": (
        "sim_bridge.sim:_advance_vehicle",
        "sim_bridge.sim:_advance_tick",
        "sim_bridge.identified:_advance_identified",
    ),
    "simulator (Python)": (
        "sim_bridge.sim:Simulation.advance",
        "sim_bridge.sim:Simulation.state",
        "sim_bridge.identified:IdentifiedVehicle.advance",
        "sim_bridge.identified:IdentifiedVehicle.state",
    ),
    "mocap sampling": (
        "sim_bridge.lockstep:MocapSampler.observe",
        "sim_bridge.lockstep:MocapSampler.pose",
        "sim_bridge.lockstep:MocapSampler.rate",
    ),
    "PX4 model (autopilot)": (
        "sim_bridge.autopilot:Autopilot.tick",
        "sim_bridge.autopilot:Autopilot.attitude_target",
        "sim_bridge.autopilot:Autopilot.position_target",
    ),
    "flight core": (
        "groundctl.flight.core:FlightCore.tick",
        "groundctl.flight.core:FlightCore.settle",
        "groundctl.flight.core:FlightCore.observe",
        "groundctl.flight.core:FlightCore.answered",
        "sim_bridge.lockstep:_Vehicle.status",
        "sim_bridge.lockstep:_carry_out",
    ),
    "controller": (),  # the flown controller's command, settle and land_detector
    "logging": (
        "sim_bridge.lockstep:_Outer.add",
        "sim_bridge.lockstep:_Outer.skip",
        "sim_bridge.lockstep:_Outer.arrays",
        "sim_bridge.sim:Simulation.log",
        "sim_bridge.identified:IdentifiedVehicle.log",
    ),
}
LOOP = "lockstep loop (the rest)"
CONTROLLER_METHODS = ("command", "settle", "land_detector")


class PartTimer:
    """Exclusive wall time per part: entering a part pauses the one it is called from."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.clock = clock
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.stack: list[list[Any]] = []

    def wrap(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        clock = self.clock
        stack, seconds, calls = self.stack, self.seconds, self.calls
        seconds.setdefault(part, 0.0)
        calls.setdefault(part, 0)

        def timed(*args: Any, **kwargs: Any) -> Any:
            now = clock()
            if stack:
                outer = stack[-1]
                seconds[outer[0]] += now - outer[1]
            frame = [part, now]
            stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                end = clock()
                seconds[part] += end - frame[1]
                calls[part] += 1
                stack.pop()
                if stack:
                    stack[-1][1] = end

        return timed


@contextmanager
def _patched(timer: PartTimer, controller_types: list[type]) -> Iterator[None]:
    """Every part's callables wrapped in ``timer`` (those this code base has), put back
    as they were on the way out."""
    targets = [(part, *found) for part, names in PARTS.items() for t in names
               if (found := _resolved(t)) is not None]  # fmt: skip
    targets += [("controller", cls, m) for cls in controller_types for m in CONTROLLER_METHODS
                if hasattr(cls, m)]  # fmt: skip
    saved: dict[tuple[int, str], tuple[Any, str, Any]] = {}
    try:
        for part, owner, attr in targets:
            if (id(owner), attr) in saved:
                continue
            own = vars(owner).get(attr)  # None: inherited, removed again on the way out
            saved[(id(owner), attr)] = (owner, attr, own)
            fn = getattr(owner, attr) if own is None else own
            fn = fn.__func__ if isinstance(fn, staticmethod) else fn
            setattr(owner, attr, timer.wrap(part, fn))
        yield
    finally:
        for owner, attr, own in reversed(saved.values()):
            if own is None:
                delattr(owner, attr)
            else:
                setattr(owner, attr, own)


def _resolved(target: str) -> tuple[Any, str] | None:
    """``module:Owner.attr`` as (owner, attr), or None where this code base has no such."""
    module_name, _, path = target.partition(":")
    *owners, attr = path.split(".")
    try:
        owner: Any = __import__(module_name, fromlist=["_"])
        for name in owners:
            owner = getattr(owner, name)
    except (AttributeError, ImportError):
        return None
    return (owner, attr) if hasattr(owner, attr) else None


@dataclass(frozen=True)
class Case:
    """A flight to profile: ``fly()`` flies it and returns the simulated seconds."""

    name: str
    fly: Callable[[], float]
    controller_types: tuple[type, ...]


@dataclass(frozen=True)
class Profile:
    """One case's profiled flight: each part's exclusive wall time and calls per simulated s."""

    case: str
    sim_seconds: float
    wall_seconds: float
    """Unprofiled, the same flight."""
    parts_us_per_s: dict[str, float]
    calls_per_s: dict[str, float]

    @property
    def factor(self) -> float:
        return self.sim_seconds / self.wall_seconds


def _timer_cost() -> float:
    """s one wrapped call adds (an empty function, 20,000 calls)."""
    timer = PartTimer()
    outer = timer.wrap("outer", lambda: inner())
    inner = timer.wrap("inner", lambda: None)
    n = 20000
    begin = time.perf_counter()
    for _ in range(n):
        outer()
    wrapped = time.perf_counter() - begin

    def bare() -> None:
        (lambda: None)()

    begin = time.perf_counter()
    for _ in range(n):
        bare()
    return max(0.0, (wrapped - (time.perf_counter() - begin)) / (2 * n))


def profile_case(case: Case) -> Profile:
    """Warm up, fly once unprofiled (the wall time), once profiled (the parts)."""
    case.fly()
    begin = time.perf_counter()
    sim_seconds = case.fly()
    wall = time.perf_counter() - begin
    timer = PartTimer()
    cost = _timer_cost()
    with _patched(timer, list(case.controller_types)):
        begin = time.perf_counter()
        case.fly()
        profiled = time.perf_counter() - begin
    parts = {part: max(0.0, timer.seconds.get(part, 0.0) - cost * timer.calls.get(part, 0))
             for part in PARTS}  # fmt: skip
    parts[LOOP] = max(0.0, profiled - sum(timer.seconds.values()))
    scale = 1e6 / sim_seconds
    return Profile(
        case.name, sim_seconds, wall, {p: s * scale for p, s in parts.items()},
        {p: timer.calls.get(p, 0) / sim_seconds for p in PARTS},
    )  # fmt: skip


def cases() -> list[Case]:
    """A campaign flight on the 6-DOF simulation (the paper's wind-path helix, cfo-mcpcc,
    mocap at 120 Hz with noise and latency, model error, 30 s) and a preflight flight on
    the px4-sih vehicle file (the figure-8, cfo-mcpcc)."""
    from groundctl.bench.campaign.flight import fly_row
    from groundctl.bench.preflight import draws, fly_draw
    from groundctl.bench.scenarios import load_scenario
    from groundctl.control.outer import MCPCCPositionController
    from groundctl.mission.schema import load_mission
    from groundctl.mission.vehicle_model import load_vehicle_model
    from sim_bridge import lockstep

    root = Path(__file__).resolve().parents[2]
    scenario = load_scenario("wind-path")
    row = {
        "scenario": "wind-path", "controller": "cfo-mcpcc", "gains": "mission", "seed": 11,
        "duration": 30.0, "wind_speed": 4.0, "wind_direction_deg": 0.0, "turbulence": 2.0,
        "payload_mass": None, "payload_length": 0.15, "payload_at": 4.0, "mass_error": 0.1,
        "inertia_error": -0.1, "thrust_error": 0.05, "motor_tau_error": 0.1,
        "mocap_noise": 0.0003, "mocap_latency": 0.005, "mocap_dropout": 0.02,
        "inner_loop": "cfo",
    }  # fmt: skip
    mission = load_mission(root / "missions" / "figure8.toml")
    vehicle = load_vehicle_model(root / "missions" / "vehicles" / "px4-sih.toml")
    draw = draws(mission, 1, 2026)[0]
    flown: list[float] = []
    original_fly = lockstep.fly

    def counting(sim: Any, *args: Any, **kwargs: Any) -> Any:
        flight = original_fly(sim, *args, **kwargs)
        flown.append(sim.time)
        return flight

    def measured(fly: Callable[[], Any]) -> Callable[[], float]:
        def run() -> float:
            lockstep.fly = counting  # type: ignore[assignment]
            try:
                fly()
            finally:
                lockstep.fly = original_fly  # type: ignore[assignment]
            return flown.pop()

        return run

    return [
        Case("campaign flight: wind-path, cfo-mcpcc, 6-DOF",
             measured(lambda: fly_row(row, scenario)), (MCPCCPositionController,)),
        Case("preflight flight: figure-8, cfo-mcpcc, px4-sih file",
             measured(lambda: fly_draw(mission, vehicle, "cfo-mcpcc", draw)),
             (MCPCCPositionController,)),
    ]  # fmt: skip


def _machine() -> str:
    cpus = os.cpu_count() or 1
    return (
        f"{platform.node()} ({platform.machine()}, {cpus} CPUs), Python {platform.python_version()}"
    )


def _commit(root: Path) -> str:
    run = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                         text=True, check=False)  # fmt: skip
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                           capture_output=True, text=True, check=False).stdout.strip()  # fmt: skip
    return (run.stdout.strip() or "unknown") + ("+changes" if dirty else "")


def record(history: Path, label: str, profiles: list[Profile]) -> dict[str, Any]:
    """Keep this run in ``history`` under ``label`` (replacing a run of that label)."""
    root = Path(__file__).resolve().parents[2]
    runs: list[dict[str, Any]] = json.loads(history.read_text()) if history.exists() else []
    run = {
        "label": label,
        "commit": _commit(root),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "machine": _machine(),
        "cases": [vars(p) | {"factor": p.factor} for p in profiles],
    }
    runs = [r for r in runs if r["label"] != label] + [run]
    history.write_text(json.dumps(runs, indent=1) + "\n")
    return run


def markdown(runs: list[dict[str, Any]], command: str) -> str:
    """docs/performance.md: per case, a row per part, a column per recorded run."""
    lines = [
        "# Where a lockstep flight's time goes",
        "",
        f"Generated by `{command}`; each column is one run of it, recorded under the "
        "change it measures (`docs/performance.json`). Do not edit by hand.",
        "",
        "µs of wall time per simulated second, one core, one flight per case after a "
        "warm-up, each part's exclusive time (a part called from another is taken out of "
        "its caller's; the timer's own cost is taken off each call). The vehicle is "
        "sim-bridge's lockstep model (the 6-DOF simulation, or the identified loop of a "
        "vehicle file), not PX4.",
        "",
        "| run | commit | date | machine |",
        "|---|---|---|---|",
    ]
    lines += [f"| {r['label']} | {r['commit']} | {r['date']} | {r['machine']} |" for r in runs]
    names = list(dict.fromkeys(c["case"] for r in runs for c in r["cases"]))
    for name in names:
        lines += ["", f"## {name}", ""]
        header = "| part | " + " | ".join(r["label"] for r in runs) + " |"
        lines += [header, "|---|" + "---:|" * len(runs)]
        parts = list(dict.fromkeys(p for r in runs for c in r["cases"] if c["case"] == name
                                   for p in c["parts_us_per_s"]))  # fmt: skip
        found = [next((c for c in r["cases"] if c["case"] == name), None) for r in runs]
        for part in parts:
            cells = ["—" if c is None else f"{c['parts_us_per_s'].get(part, 0.0):,.0f}"
                     for c in found]  # fmt: skip
            lines.append(f"| {part} | " + " | ".join(cells) + " |")
        total = ["—" if c is None else f"**{sum(c['parts_us_per_s'].values()):,.0f}**"
                 for c in found]  # fmt: skip
        lines.append("| **all (profiled)** | " + " | ".join(total) + " |")
        wall = ["—" if c is None else f"{1e6 * c['wall_seconds'] / c['sim_seconds']:,.0f}"
                for c in found]  # fmt: skip
        lines.append("| unprofiled flight | " + " | ".join(wall) + " |")
        factor = ["—" if c is None else f"{c['factor']:.0f}×" for c in found]
        lines.append("| **× real time** (unprofiled) | " + " | ".join(factor) + " |")
    return "\n".join(lines) + "\n"
