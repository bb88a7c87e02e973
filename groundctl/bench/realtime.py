"""How much faster than real time the simulated vehicle runs (issue 3's figure of merit).

Each case flies ``duration`` simulated seconds in the lockstep :class:`Simulation` after
a short warm-up (numba compiles, or loads its cache, on first use); the wall time is the
median over ``repeats`` runs on one core.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from groundctl.control.registry import controller_spec, make_controller
from groundctl.control.types import Reference
from sim_bridge.disturbances.payloads import SlungPayload
from sim_bridge.disturbances.wind import Dryden, FanJet
from sim_bridge.inner.attitude import InnerLoopConfig
from sim_bridge.sim import Simulation, SimulationConfig, hover_setpoint

HOME = (0.0, 0.0, -1.5)


@dataclass(frozen=True)
class RealTimeFactor:
    """One case: simulated seconds per wall second, with the rates it ran at."""

    case: str
    sim_seconds: float
    wall_seconds: float
    factor: float
    physics_hz: float
    inner_hz: float
    outer_hz: float | None
    repeats: int


@dataclass(frozen=True)
class _Case:
    name: str
    config: SimulationConfig
    outer: str | None


def _cases() -> list[_Case]:
    loaded = SimulationConfig(
        airborne=True,
        initial_position=HOME,
        wind=(Dryden(w20=10.0), FanJet.aimed_at(HOME, 1.0, (1.0, 0.0, 0.0), 4.5)),
        payloads=(("load", SlungPayload(0.5, 0.15)),),
    )
    hover = [
        _Case(
            f"hover, {kind} inner loop",
            SimulationConfig(
                airborne=True, initial_position=HOME, inner=InnerLoopConfig(kind=kind)
            ),
            None,
        )
        for kind in ("cfo", "ieso", "px4")
    ]
    return [
        *hover,
        _Case(
            "hold, cfo-mcpcc outer",
            SimulationConfig(airborne=True, initial_position=HOME),
            "cfo-mcpcc",
        ),
        _Case("hold, px4-pid outer, Dryden + fan + slung load", loaded, "px4-pid"),
    ]


def _runner(case: _Case, duration: float) -> Callable[[], None]:
    def run() -> None:
        sim = Simulation(case.config)
        if case.outer is None:
            sim.hold(duration, hover_setpoint(sim.vehicle))
            return
        controller = make_controller(case.outer, sim.vehicle.known_model())
        sim.fly(
            controller, lambda t: Reference(np.array(HOME)), duration, controller_name=case.outer
        )

    return run


def measure_realtime(duration: float = 60.0, repeats: int = 3) -> list[RealTimeFactor]:
    """Every case, ``duration`` simulated seconds, median wall time of ``repeats``."""
    results = []
    for case in _cases():
        _runner(case, 0.1)()  # compile or load the numba cache
        walls = []
        for _ in range(repeats):
            begin = time.perf_counter()
            _runner(case, duration)()
            walls.append(time.perf_counter() - begin)
        wall = statistics.median(walls)
        outer_hz = controller_spec(case.outer).rate_hz if case.outer else None
        results.append(
            RealTimeFactor(
                case.name,
                duration,
                wall,
                duration / wall,
                case.config.physics_hz,
                case.config.inner.rate_hz,
                outer_hz,
                repeats,
            )
        )
    return results


def format_realtime(results: list[RealTimeFactor]) -> str:
    """The table ``make bench`` prints."""
    lines = [
        f"{'case':<48} {'physics':>8} {'inner':>6} {'outer':>6} {'wall s':>7} {'× real time':>12}",
    ]
    for r in results:
        outer = f"{r.outer_hz:g}" if r.outer_hz else "-"
        lines.append(
            f"{r.case:<48} {r.physics_hz:>6g}Hz {r.inner_hz:>4g}Hz {outer:>4}Hz "
            f"{r.wall_seconds:7.3f} {r.factor:11.0f}×"
        )
    return "\n".join(lines)
