"""How much faster than real time the simulated vehicle runs (issue 3's figure of merit).

Each case flies ``duration`` simulated seconds in the lockstep :class:`Simulation` after
a short warm-up (numba compiles, or loads its cache, on first use): a hover on a fixed
setpoint, or a hold with an outer loop through the flight core (then a little more: the
landing and disarm that end the flight); the wall time is the median over ``repeats``
runs on one core.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from groundctl.control.registry import controller_spec, make_controller
from groundctl.control.types import Reference
from groundctl.flight.core import FlightPlan
from groundctl.mission.schema import GuardLimits
from sim_bridge import lockstep
from sim_bridge.disturbances.payloads import SlungPayload
from sim_bridge.disturbances.wind import Dryden, FanJet
from sim_bridge.inner.attitude import InnerLoopConfig
from sim_bridge.lockstep import ReferenceTrajectory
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
        model = sim.vehicle.known_model()
        spec = controller_spec(case.outer)
        hold = ReferenceTrajectory(lambda t: Reference(np.array(HOME)), duration)
        plan = FlightPlan(lambda start: hold, GuardLimits(), spec.rate_hz, model.hover_thrust)
        lockstep.fly(sim, make_controller(case.outer, model), plan)

    return run


ROTORPY_RATES = (100.0, 1000.0)


def measure_rotorpy(duration: float) -> list[RealTimeFactor]:
    """The same hover in RotorPy (``pip install -e ".[bench]"``), for the ratio: its
    Hummingbird with its SE3 controller, one rate for physics and control (``sim_rate``),
    integrated by scipy's ``solve_ivp`` each step. One run per rate (it is slow); an
    empty list if RotorPy is not installed."""
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.environments import Environment
        from rotorpy.trajectories.hover_traj import HoverTraj
        from rotorpy.vehicles.hummingbird_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return []
    results = []
    for rate in ROTORPY_RATES:
        env = Environment(
            vehicle=Multirotor(quad_params), controller=SE3Control(quad_params),
            trajectory=HoverTraj(), sim_rate=rate,
        )  # fmt: skip
        begin = time.perf_counter()
        env.run(t_final=duration, plot=False, animate_bool=False, verbose=False)
        wall = time.perf_counter() - begin
        name = f"hover, RotorPy 3 SE3 (Hummingbird), sim_rate {rate:g}"
        results.append(RealTimeFactor(name, duration, wall, duration / wall, rate, rate, None, 1))
    return results


def measure_realtime(duration: float = 60.0, repeats: int = 3) -> list[RealTimeFactor]:
    """Every case, ``duration`` simulated seconds, median wall time of ``repeats``; then
    RotorPy's hover, when it is installed."""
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
    return results + measure_rotorpy(duration)


def format_realtime(results: list[RealTimeFactor]) -> str:
    """The table ``make bench`` prints."""
    lines = [
        f"{'case':<48} {'physics':>8} {'inner':>6} {'outer':>6} {'wall s':>7} {'× real time':>12}",
    ]
    for r in results:
        outer = f"{r.outer_hz:g}" if r.outer_hz else "-"
        lines.append(
            f"{r.case:<48} {r.physics_hz:>6g}Hz {r.inner_hz:>4g}Hz {outer:>4}Hz "
            f"{r.wall_seconds:7.3f} {r.factor:11.1f}×"
        )
    ours = next((r for r in results if r.case == "hover, cfo inner loop"), None)
    theirs = next((r for r in results if "RotorPy" in r.case and r.physics_hz == 1000), None)
    if ours is not None and theirs is not None:
        lines.append(
            f"\nour 1 kHz hover runs {ours.factor / theirs.factor:.0f}× as fast as RotorPy's "
            "at its sim_rate 1000 (same run, same machine)"
        )
    return "\n".join(lines)
