"""``groundctl bench SCENARIO…``: every selected controller through the paper's
experiments in the lockstep sim, same seeds for all, seen through the loopback path's
mocap (noise, latency, velocity filter) and setpoint transport delay, so a figure here
means what the same flight under ``groundctl fly --sim`` would.

Each controller flies twice: with the ``published`` settings (Tables 2–4, PX4's
defaults) and with the scenario file's ``mission`` gains (documented per controller in
the file). Both are reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundctl.bench.scenarios import INNER_LOOP_OF, Scenario
from groundctl.control.registry import controller_spec, make_config, make_controller
from groundctl.control.types import ConfigError, G, Vec
from groundctl.logs.metrics import tracking_metrics
from groundctl.mission.schema import GuardLimits
from sim_bridge.disturbances.payloads import SlungPayload, midpoint_of_motors_1_4
from sim_bridge.disturbances.wind import WindTunnel
from sim_bridge.dynamics.vehicle import load_vehicle
from sim_bridge.inner.attitude import InnerLoopConfig
from sim_bridge.mavlink.params import DISTURBANCE_PARAMS, PARAM_BY_NAME
from sim_bridge.sim import MocapModel, Setpoint, Simulation, SimulationConfig, SimulationLog

TRANSPORT_DELAY = 0.01
"""s from groundctl's setpoint to sim-bridge's inner loop in loopback: MAVSDK and UDP
(~1 ms) plus half of sim-bridge's 10 ms setpoint tick."""
GAIN_SETS = ("published", "mission")
"""The default sets; ``tuned`` (the bounded search of ``tuning.py``) is added by ``make bench``."""


@dataclass(frozen=True)
class BenchRun:
    """One controller through one scenario (DESIGN 7's JSON fields and more)."""

    scenario: str
    controller: str
    gains: str
    seed: int
    lost_control: bool
    reason: str
    duration_s: float
    rmse_m: float = math.nan
    mae_m: list[float] = field(default_factory=lambda: [math.nan] * 3)
    max_err_m: list[float] = field(default_factory=lambda: [math.nan] * 3)
    f_hat_rms_error: list[float] | None = None
    """RMS of f̂ − f_true per axis over the window (m/s², or rad/s² for inner loops)."""
    roll_mae_deg: float = math.nan
    loss_level: int | None = None
    levels_flown: list[int] = field(default_factory=list)
    paper: dict[str, Any] = field(default_factory=dict)
    """The paper's figures for this controller, if it reports any."""
    trace: dict[str, Vec] | None = field(default=None, repr=False, compare=False)
    """Outer-tick time series for plots (not part of the JSON report)."""

    def report(self) -> dict[str, Any]:
        """The JSON record (DESIGN 7)."""
        record = {k: v for k, v in self.__dict__.items() if k != "trace"}
        return record


def lost_control(log: SimulationLog, guard: GuardLimits, window: tuple[float, float]) -> str | None:
    """The runtime guard's verdict on a lockstep flight: the earliest of leaving the
    geofence, tilting past the limit, touching the ground while the mission is flying,
    or a non-finite state, with its time."""
    finite = np.all(np.isfinite(log.position), axis=1) & np.all(np.isfinite(log.euler), axis=1)
    lo, hi = np.array(guard.geofence_min), np.array(guard.geofence_max)
    with np.errstate(invalid="ignore"):
        outside = np.any((log.position < lo) | (log.position > hi), axis=1) & finite
        cos_tilt = np.cos(log.euler[:, 0]) * np.cos(log.euler[:, 1])
        tilt = np.degrees(np.arccos(np.clip(np.where(finite, cos_tilt, 1.0), -1.0, 1.0)))
    flying = (log.t > window[0]) & (log.t < window[1])
    events = {
        "diverged (non-finite state)": ~finite,
        "geofence": outside,
        f"tilt {tilt.max():.0f}°": tilt > guard.max_tilt_deg,
        "crashed": log.landed & flying & finite,
    }
    first = [(int(np.argmax(rows)), name) for name, rows in events.items() if rows.any()]
    if not first:
        return None
    index, name = min(first)
    return f"{name} at t = {log.t[index]:.1f} s"


def _observer_error(f_hat: Vec, f_true: Vec, keep: Vec) -> list[float] | None:
    estimate, truth = f_hat[keep], f_true[keep]
    ok = np.all(np.isfinite(estimate), axis=1) & np.all(np.isfinite(truth), axis=1)
    if not ok.any():
        return None
    return [float(v) for v in np.sqrt(np.mean((estimate[ok] - truth[ok]) ** 2, axis=0))]


def _schedule(scenario: Scenario) -> list[tuple[float, Callable[[Simulation], None]]]:
    """The mission's disturbances as sim actions, through the same SIM_* parameter
    mapping sim-bridge applies when groundctl sets them on the wire."""
    values = {name: PARAM_BY_NAME[name].default for name in DISTURBANCE_PARAMS}
    actions = []
    for change in scenario.mission.disturbances:

        def act(sim: Simulation, params: tuple[tuple[str, float], ...] = change.params) -> None:
            for name, value in params:
                values[name] = value
                sim.apply_disturbance_param(name, dict(values), seed=sim.config.seed)

        actions.append((change.at, act))
    return actions


def run_outer(
    scenario: Scenario,
    name: str,
    gains: str,
    seed: int,
    truncate: float | None = None,
    overrides: dict[str, Any] | None = None,
) -> BenchRun:
    """Fly ``name`` through an outer scenario with the ``gains`` set: ``published``,
    ``mission`` (the file's), or ``tuned`` (``overrides`` from the bounded search)."""
    mission = scenario.mission
    vehicle = load_vehicle(mission.vehicle)
    if gains == "mission":
        config = mission.config_for(name)
    else:
        config = make_config(name, overrides if gains == "tuned" else None)
    rate = mission.rate_hz or controller_spec(name).rate_hz
    controller = make_controller(name, vehicle.known_model(), 1.0 / rate, config)
    mission.check_reference()
    trajectory = mission.trajectory()
    duration = trajectory.duration if truncate is None else min(truncate, trajectory.duration)
    sim = Simulation(SimulationConfig(vehicle=vehicle, transport_delay=TRANSPORT_DELAY, seed=seed))
    log = sim.fly(
        controller, trajectory.at, duration, rate, name,
        measurement=MocapModel(seed=seed), actions=_schedule(scenario),
    )  # fmt: skip
    start, end = mission.tracking_window()
    window = (start, min(end, duration))
    rows = np.minimum(np.searchsorted(log.t, log.t_outer), len(log.t) - 1)
    metrics = tracking_metrics(log.t_outer, log.position[rows], log.reference, window)
    keep = (log.t_outer >= window[0]) & (log.t_outer <= window[1])
    reason = lost_control(log, mission.guard, window)
    trace = {
        "t": log.t_outer, "position": log.position[rows], "reference": log.reference,
        "f_hat": log.f_hat_velocity, "f_true": log.f_true_velocity,
    }  # fmt: skip
    return BenchRun(
        scenario.name, name, gains, seed, reason is not None, reason or "completed",
        float(metrics["duration_s"]),  # type: ignore[arg-type]
        rmse_m=float(metrics["rmse_m"]),  # type: ignore[arg-type]
        mae_m=list(metrics["mae_m"]),  # type: ignore[call-overload]
        max_err_m=list(metrics["max_err_m"]),  # type: ignore[call-overload]
        f_hat_rms_error=_observer_error(log.f_hat_velocity, log.f_true_velocity, keep),
        paper={k: v[name] for k, v in scenario.paper.items() if name in v}, trace=trace,
    )  # fmt: skip


def _stand(scenario: Scenario, name: str, seed: int, **config: Any) -> Simulation:
    vehicle = load_vehicle(scenario.mission.vehicle)
    return Simulation(
        SimulationConfig(
            vehicle=vehicle,
            translation_locked=True,
            initial_position=(0.0, 0.0, -1.0),
            inner=InnerLoopConfig(kind=INNER_LOOP_OF[name]),
            seed=seed,
            **config,
        )
    )


def run_inner(scenario: Scenario, name: str, seed: int, truncate: float | None = None) -> BenchRun:
    opts = scenario.options
    vehicle = load_vehicle(scenario.mission.vehicle)
    duration = scenario.mission.trajectory().duration
    duration = duration if truncate is None else min(truncate, duration)
    paper = {k: v[name] for k, v in scenario.paper.items() if name in v}
    if scenario.metric == "roll_mae":
        mass, length = opts["side_payload"]
        payload = SlungPayload(mass, length, midpoint_of_motors_1_4(vehicle))
        sim = _stand(scenario, name, seed, payloads=(("side", payload),))
        thrust = (vehicle.mass + mass) * G / vehicle.max_thrust
        amplitude, period = math.radians(opts["roll_amplitude_deg"]), opts["roll_period_s"]
        commanded = []
        for k in range(round(duration * 100)):
            roll = amplitude * math.sin(2 * math.pi * k * 0.01 / period)
            sim.send(Setpoint.from_euler(roll, 0.0, 0.0, thrust))
            start = sim.time
            sim.advance(0.01)
            commanded.append((start, sim.time, roll))
        log = sim.log()
        starts = np.array([c[0] for c in commanded])
        tick = np.clip(np.searchsorted(starts, log.t, side="left") - 1, 0, len(starts) - 1)
        reference = np.array([c[2] for c in commanded])[tick]  # held through each tick
        keep = log.t > min(opts["settle_s"], duration / 2)
        error = np.degrees(np.abs(log.euler[keep, 0] - reference[keep]))
        tilt = float(np.degrees(np.abs(log.euler[:, :2]).max()))
        lost = not np.isfinite(tilt) or tilt > opts["lost_tilt_deg"] + opts["roll_amplitude_deg"]
        return BenchRun(
            scenario.name, name, "published", seed, lost, "lost attitude" if lost else "completed",
            duration, roll_mae_deg=float(np.mean(error)),
            f_hat_rms_error=_observer_error(log.f_hat_attitude, log.f_true_attitude, keep),
            paper=paper,
        )  # fmt: skip
    flown, loss = [], None
    for level in opts["tunnel_levels"]:
        sim = _stand(scenario, name, seed, wind=(WindTunnel.at_level(level),))
        log = sim.hold(duration, Setpoint.from_euler(0.0, 0.0, 0.0, vehicle.hover_throttle))
        flown.append(level)
        tilt = np.degrees(np.abs(log.euler[:, :2]))
        if not np.all(np.isfinite(tilt)) or tilt.max() > opts["lost_tilt_deg"]:
            loss = level
            break
    return BenchRun(
        scenario.name, name, "published", seed, loss is not None,
        f"lost control at level {loss}" if loss else f"held every level to {flown[-1]}",
        duration * len(flown), loss_level=loss, levels_flown=flown, paper=paper,
    )  # fmt: skip


def run_bench(
    scenarios: list[Scenario],
    controllers: list[str] | None = None,
    seeds: int = 1,
    gain_sets: tuple[str, ...] = GAIN_SETS,
    truncate: float | None = None,
    progress: Callable[[int, int, BenchRun], None] | None = None,
    tuned: dict[str, dict[str, Any]] | None = None,
) -> list[BenchRun]:
    """Every (scenario, controller, gain set, seed) the scenario supports, in order;
    the ``tuned`` set needs each controller's overrides from the bounded search."""
    unknown = set(gain_sets) - {"published", "mission", "tuned"}
    if unknown:
        raise ConfigError(f"unknown gain set(s) {sorted(unknown)}: published, mission, tuned")
    if "tuned" in gain_sets and tuned is None:
        raise ConfigError("the tuned gain set needs the bounded search's results")
    plan: list[tuple[Scenario, str, str, int]] = []
    for scenario in scenarios:
        names = [c for c in (controllers or scenario.controllers()) if c in scenario.controllers()]
        sets = ("published",) if scenario.kind == "inner" else gain_sets
        plan += [(scenario, n, g, s) for n in names for g in sets for s in range(seeds)]
    runs = []
    for i, (scenario, name, gains, seed) in enumerate(plan):
        if scenario.kind == "inner":
            run = run_inner(scenario, name, seed, truncate)
        else:
            overrides = (tuned or {}).get(name) if gains == "tuned" else None
            run = run_outer(scenario, name, gains, seed, truncate, overrides)
        runs.append(run)
        if progress is not None:
            progress(i + 1, len(plan), run)
    return runs


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "—"
    if isinstance(value, list):
        return ", ".join(_fmt(v, 3) for v in value)
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _mean(runs: list[BenchRun], key: str) -> Any:
    values = [getattr(r, key) for r in runs]
    if isinstance(values[0], list):
        return [float(np.mean(v)) for v in zip(*values, strict=True)]
    if values[0] is None or isinstance(values[0], int):
        return values[0]
    return float(np.mean(values))


def format_tables(scenarios: list[Scenario], runs: list[BenchRun]) -> str:
    """One paper-style table per scenario: ours beside the paper's, per gain set (means
    over seeds; a controller that lost control in any seed says so)."""
    out = []
    for scenario in scenarios:
        mine = [r for r in runs if r.scenario == scenario.name]
        if not mine:
            continue
        out.append(f"## {scenario.name}: {scenario.mission.description}")
        by_key: dict[tuple[str, str], list[BenchRun]] = {}
        for r in mine:
            by_key.setdefault((r.controller, r.gains), []).append(r)
        if scenario.metric in ("rmse", "hover"):
            label = "RMSE m" if scenario.metric == "rmse" else "max |e| x, y, z m / MAE x, y, z m"
            out.append(f"| controller | gains | {label} | paper | f̂ RMS error x, y, z m/s² | |")
            out.append("|---|---|---|---|---|---|")
        else:
            label = "roll MAE °" if scenario.metric == "roll_mae" else "loses control at level"
            out.append(f"| inner loop | {label} | paper | f̂ RMS error r, p, y rad/s² | |")
            out.append("|---|---|---|---|---|")
        for (name, gains), group in by_key.items():
            lost = [r for r in group if r.lost_control]
            verdict = f"LOST ({lost[0].reason})" if lost else ""
            f_hat = _fmt(_mean(group, "f_hat_rms_error")) if group[0].f_hat_rms_error else "—"
            paper = group[0].paper
            if scenario.metric == "rmse":
                ours, theirs = _fmt(_mean(group, "rmse_m")), _fmt(paper.get("rmse_m"))
            elif scenario.metric == "hover":
                ours = f"{_fmt(_mean(group, 'max_err_m'))} / {_fmt(_mean(group, 'mae_m'))}"
                theirs = f"{_fmt(paper.get('max_error_m'))} / {_fmt(paper.get('mae_m'))}"
            elif scenario.metric == "roll_mae":
                ours, theirs = (
                    _fmt(_mean(group, "roll_mae_deg"), 3),
                    _fmt(paper.get("roll_mae_deg")),
                )
            else:
                level = group[0].loss_level
                ours = str(level) if level else f"none up to {group[0].levels_flown[-1]}"
                theirs, verdict = _fmt(paper.get("loss_level")), ""
            if scenario.kind == "inner":
                out.append(f"| {name} | {ours} | {theirs} | {f_hat} | {verdict} |")
            else:
                out.append(f"| {name} | {gains} | {ours} | {theirs} | {f_hat} | {verdict} |")
        out.append("")
    return "\n".join(out)
