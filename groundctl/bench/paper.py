"""``groundctl bench SCENARIO…``: every selected controller through the paper's
experiments in the lockstep sim, same seeds for all, seen through the loopback path's
mocap (noise, latency, velocity filter) and setpoint transport delay, so a figure here
means what the same flight under ``groundctl fly --sim`` would.

Each controller flies with the ``published`` settings (Tables 2–4, PX4's defaults) —
an observer-bearing one under both readings of its observer's known input, the
``commanded`` virtual control (the paper's eq. 20) and the one ``realised`` along the
measured attitude — and with the scenario file's ``mission`` gains (documented per
controller in the file). All are reported, and each observer is scored against the
lumped disturbance of its own reading.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundctl.bench.scenarios import INNER_LOOP_OF, Scenario, inner_sensors
from groundctl.control.registry import (
    CONTROLLERS,
    controller_spec,
    make_config,
    make_controller,
    variant_label,
)
from groundctl.control.types import ConfigError, G, Vec
from groundctl.flight.core import FlightPlan
from groundctl.logs.metrics import tracking_metrics
from groundctl.mission.vehicle_model import VehicleModel
from labspec.vehicle import load_vehicle
from sim_bridge import lockstep
from sim_bridge.disturbances.payloads import SlungPayload, midpoint_of_motors_1_4
from sim_bridge.disturbances.wind import WindTunnel
from sim_bridge.identified import IdentifiedVehicle, VehicleDifference, file_vehicle
from sim_bridge.inner.attitude import InnerLoopConfig
from sim_bridge.sim import MocapModel, Setpoint, Simulation, SimulationConfig, SimulationLog

TRANSPORT_DELAY = 0.01
"""s from groundctl's setpoint to sim-bridge's inner loop in loopback: MAVSDK and UDP
(~1 ms) plus half of sim-bridge's 10 ms setpoint tick."""
GAIN_SETS = ("published", "mission")
"""The default sets; ``tuned`` (the bounded search of ``tuning.py``) is added by ``make bench``."""
OBSERVER_READINGS = ("commanded", "realised")
"""The published gains are flown under both readings of the observer input."""
ModelError = tuple[float, float, float, float]
"""Fractions by which the flown vehicle's mass, inertia, thrust coefficient and motor
time constants differ from its description (:meth:`labspec.vehicle.Vehicle.with_errors`)."""
VARIANTS: dict[str, dict[str, Any]] = {
    "ladrc": {"velocity_feedforward": True},
    "nlmpc": {"offset_free": True, "reference_acceleration": True},
    "px4-pid": {"reference_acceleration": True},
}
"""Flown beside the literal controllers at the published gains, each labelled with what
it adds (the helpers an earlier bench gave NLMPC and PX4-PID without saying so)."""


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
    lost_at: float = math.nan
    """s of mission time when control was lost (NaN: it was not)."""
    observer_input: str = "none"
    """``commanded`` or ``realised`` (the observer's known input), ``none`` without one."""
    label: str = ""
    """The controller's name, or ``name + what it adds`` for a variant."""
    rmse_m: float = math.nan
    rmse_axes_m: list[float] = field(default_factory=lambda: [math.nan] * 3)
    mae_m: list[float] = field(default_factory=lambda: [math.nan] * 3)
    max_err_m: list[float] = field(default_factory=lambda: [math.nan] * 3)
    f_hat_rms_error: list[float] | None = None
    """RMS of f̂ − f_true per axis over the window (m/s², or rad/s² for inner loops)."""
    f_true_variation: list[float] | None = None
    """Standard deviation of f_true per axis over the window: the part an observer has
    to follow (inner loops, whose lumped disturbances are in each loop's own units)."""
    roll_mae_deg: float = math.nan
    loss_level: int | None = None
    levels_flown: list[int] = field(default_factory=list)
    level_moments: list[tuple[float, float, float, float]] = field(default_factory=list)
    """Per tunnel level flown: mean and rms (N·m) of the lumped roll, then pitch,
    disturbance."""
    paper: dict[str, Any] = field(default_factory=dict)
    """The paper's figures for this controller, if it reports any."""
    phases: list[str] = field(default_factory=list)
    """The flight core's phases, in order (preflight … landed), for an outer flight."""
    events: list[tuple[float, str]] = field(default_factory=list)
    """The flight core's events with their mission times: every transition with its
    cause, every command's answer (an outer flight)."""
    trace: dict[str, Vec] | None = field(default=None, repr=False, compare=False)
    """Time series (not part of the JSON report): outer ticks for the plots; the scored
    window's f̂ and f_true for payload-roll."""

    def report(self) -> dict[str, Any]:
        """The JSON record (DESIGN 7)."""
        record = {k: v for k, v in self.__dict__.items() if k != "trace"}
        return record


def _observer_error(f_hat: Vec, f_true: Vec, keep: Vec) -> list[float] | None:
    estimate, truth = f_hat[keep], f_true[keep]
    ok = np.all(np.isfinite(estimate), axis=1) & np.all(np.isfinite(truth), axis=1)
    if not ok.any():
        return None
    return [float(v) for v in np.sqrt(np.mean((estimate[ok] - truth[ok]) ** 2, axis=0))]


def _variation(f_true: Vec, keep: Vec) -> list[float] | None:
    truth = f_true[keep]
    truth = truth[np.all(np.isfinite(truth), axis=1)]
    return [float(v) for v in np.std(truth, axis=0)] if len(truth) else None


def run_outer(
    scenario: Scenario,
    name: str,
    gains: str,
    seed: int,
    truncate: float | None = None,
    overrides: dict[str, Any] | None = None,
    observer: str | None = None,
    variant: dict[str, Any] | None = None,
    model_error: ModelError | None = None,
    mocap: MocapModel | None = None,
    inner_loop: str = "cfo",
    vehicle_file: VehicleModel | None = None,
    difference: VehicleDifference | None = None,
) -> BenchRun:
    """Fly ``name`` through an outer scenario with the ``gains`` set: ``published``,
    ``mission`` (the file's), or ``tuned`` (``overrides`` from the bounded search);
    ``observer`` reads the observer input so instead of as the set says; ``variant``
    switches on additions of :data:`~groundctl.control.registry.ADDITIONS`.
    ``model_error`` builds the flown vehicle differently from the one the controller and
    the inner loop (``inner_loop``: ``cfo`` or ``px4``) are told of; ``mocap`` replaces the
    loopback path's measurement (its seed is ``seed``). With ``vehicle_file`` the flight is
    on the vehicle that file describes (its identified attitude loop over a point mass,
    :func:`sim_bridge.identified.file_vehicle`), off it by ``difference``, in place of the
    mission's 6-DOF vehicle (``model_error`` and ``inner_loop`` are then the 6-DOF's own
    and must be left at none and ``cfo``)."""
    mission = scenario.mission
    if vehicle_file is not None and (any(model_error or ()) or inner_loop != "cfo"):
        raise ConfigError(
            f"{vehicle_file.source}: a vehicle file's uncertainty is hover_thrust_error, "
            "loop_frequency_error and loop_delay_error; the 6-DOF model errors and inner loop "
            "do not apply to it"
        )
    vehicle = load_vehicle(mission.vehicle)
    flown = vehicle if model_error is None else vehicle.with_errors(*model_error)
    if gains == "mission":
        config = mission.config_for(name)
    else:
        config = make_config(name, overrides if gains == "tuned" else None)
    if observer is not None:
        config = dataclasses.replace(config, observer_input=observer)
    if variant:
        config = dataclasses.replace(config, **variant)
    reading = observer_reading(config)
    rate = mission.rate_hz or controller_spec(name).rate_hz
    model = vehicle.known_model() if vehicle_file is None else vehicle_file.known_model()
    controller = make_controller(name, model, 1.0 / rate, config)
    plan = FlightPlan.for_mission(mission, rate, model.hover_thrust, truncate)
    sim: Simulation | IdentifiedVehicle
    if vehicle_file is None:
        sim = Simulation(SimulationConfig(
            vehicle=flown, design_vehicle=vehicle, inner=InnerLoopConfig(kind=inner_loop),
            transport_delay=TRANSPORT_DELAY, seed=seed,
        ))  # fmt: skip
    else:
        sim = file_vehicle(vehicle_file, rate, difference or VehicleDifference(), seed)
    measurement = MocapModel(seed=seed) if mocap is None else dataclasses.replace(mocap, seed=seed)
    flight = lockstep.fly(sim, controller, plan, measurement)  # type: ignore[arg-type]
    log, outcome = flight.log, flight.outcome
    if outcome.kind == "refused":
        raise ConfigError(f"{scenario.name} with {name}: {outcome.reason}")
    window = plan.tracking_window
    metrics = tracking_metrics(log.t_outer, flight.truth, log.reference, window)
    keep = (log.t_outer >= window[0]) & (log.t_outer <= window[1])
    lost = outcome.kind == "lost"
    reason = f"{outcome.reason} at t = {outcome.at:.1f} s" if lost else outcome.summary
    f_true = log.f_true_velocity_realised if reading == "realised" else log.f_true_velocity
    trace = {
        "t": log.t_outer, "position": flight.truth, "reference": log.reference,
        "f_hat": log.f_hat_velocity, "f_true": f_true,
    }  # fmt: skip
    return BenchRun(
        scenario.name, name, gains, seed, lost, reason,
        float(metrics["duration_s"]),  # type: ignore[arg-type]
        lost_at=outcome.at if lost else math.nan,
        observer_input=reading,
        label=variant_label(name, config),
        rmse_m=float(metrics["rmse_m"]),  # type: ignore[arg-type]
        rmse_axes_m=list(metrics["rmse_axes_m"]),  # type: ignore[call-overload]
        mae_m=list(metrics["mae_m"]),  # type: ignore[call-overload]
        max_err_m=list(metrics["max_err_m"]),  # type: ignore[call-overload]
        f_hat_rms_error=_observer_error(log.f_hat_velocity, f_true, keep),
        paper={} if variant else {k: v[name] for k, v in scenario.paper.items() if name in v},
        trace=trace, phases=[str(p) for p in flight.phases],
        events=[(round(t, 3), text) for t, text in flight.events],
    )  # fmt: skip


def _stand(scenario: Scenario, name: str, seed: int, **config: Any) -> Simulation:
    vehicle = load_vehicle(scenario.mission.vehicle)
    return Simulation(
        SimulationConfig(
            vehicle=vehicle,
            translation_locked=True,
            stand_pivot=scenario.options.get("stand_pivot"),
            inner_sensors=inner_sensors(scenario.options),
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
        release = math.radians(opts["payload_release_deg"])
        payload = SlungPayload(mass, length, midpoint_of_motors_1_4(vehicle), release_angle=release)
        sim = _stand(scenario, name, seed, payloads=(("side", payload),))
        thrust = (vehicle.mass + mass) * G / vehicle.max_thrust
        amplitude, period = math.radians(opts["roll_amplitude_deg"]), opts["roll_period_s"]
        # The reference at the inner loop's own rate, as an onboard generator makes it: a
        # staircase at a slower rate would put its steps, through HOD3 and the motors'
        # lag, into the lumped disturbance at that rate, the same for every observer.
        step = 1.0 / sim.config.inner.rate_hz
        commanded = []
        for k in range(round(duration / step)):
            roll = amplitude * math.sin(2 * math.pi * k * step / period)
            sim.send(Setpoint.from_euler(roll, 0.0, 0.0, thrust))
            start = sim.time
            sim.advance(step)
            commanded.append((start, sim.time, roll))
        log = sim.log()
        starts = np.array([c[0] for c in commanded])
        tick = np.clip(np.searchsorted(starts, log.t, side="left") - 1, 0, len(starts) - 1)
        reference = np.array([c[2] for c in commanded])[tick]  # held through each tick
        keep = log.t > min(opts["settle_s"], duration / 2)
        euler = log.true_euler
        error = np.degrees(np.abs(euler[keep, 0] - reference[keep]))
        tilt = float(np.degrees(np.abs(euler[:, :2]).max()))
        lost = not np.isfinite(tilt) or tilt > opts["lost_tilt_deg"] + opts["roll_amplitude_deg"]
        return BenchRun(
            scenario.name, name, "published", seed, lost, "lost attitude" if lost else "completed",
            duration, roll_mae_deg=float(np.mean(error)),
            f_hat_rms_error=_observer_error(log.f_hat_attitude, log.f_true_attitude, keep),
            f_true_variation=_variation(log.f_true_attitude, keep),
            paper=paper,
            trace={"t": log.t[keep], "f_hat": log.f_hat_attitude[keep],
                   "f_true": log.f_true_attitude[keep]},
        )  # fmt: skip
    flown, loss, moments = [], None, []
    for level in opts["tunnel_levels"]:
        tunnel = WindTunnel.at_level(level)
        wind: tuple[Any, ...] = (tunnel,)
        if opts["tunnel_turbulence"] is not None:
            intensity, scale = opts["tunnel_turbulence"]
            wind += (tunnel.turbulence(intensity, scale, seed),)
        sim = _stand(scenario, name, seed, wind=wind)
        log = sim.hold(duration, Setpoint.from_euler(0.0, 0.0, 0.0, vehicle.hover_throttle))
        flown.append(level)
        moments.append(_stand_moments(log, np.diag(sim.airframe.inertia)))
        tilt = np.degrees(np.abs(log.true_euler[:, :2]))
        if not np.all(np.isfinite(tilt)) or tilt.max() > opts["lost_tilt_deg"]:
            loss = level
            break
    return BenchRun(
        scenario.name, name, "published", seed, loss is not None,
        f"lost control at level {loss}" if loss else f"held every level to {flown[-1]}",
        duration * len(flown), loss_level=loss, levels_flown=flown, level_moments=moments,
        paper=paper,
    )  # fmt: skip


def _stand_moments(log: SimulationLog, inertia: Vec) -> tuple[float, float, float, float]:
    """Mean and rms about it (N·m) of the roll, then pitch, moment eq. (7)'s lumped
    disturbance stands for (``f_true`` × the stand's inertia about the pivot), past the
    first second."""
    out: list[float] = []
    for axis in (0, 1):
        f = log.f_true_attitude[log.t > 1.0, axis]
        f = f[np.isfinite(f)]
        out += (
            [float(np.mean(f) * inertia[axis]), float(np.std(f) * inertia[axis])]
            if len(f)
            else [math.nan, math.nan]
        )
    return out[0], out[1], out[2], out[3]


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
    Flight = tuple[Scenario, str, str, str | None, dict[str, Any] | None, int]
    plan: list[Flight] = []
    for scenario in scenarios:
        names = [c for c in (controllers or scenario.controllers()) if c in scenario.controllers()]
        sets = ("published",) if scenario.kind == "inner" else gain_sets
        for n in names:
            for g in sets:
                readings: tuple[str | None, ...] = (None,)
                variants: list[dict[str, Any] | None] = [None]
                if scenario.kind == "outer" and g == "published":
                    if observer_reading(make_config(n)) != "none":
                        readings = OBSERVER_READINGS
                    if n in VARIANTS:
                        variants.append(VARIANTS[n])
                plan += [(scenario, n, g, o, v, s) for v in variants for o in readings
                         for s in range(seeds)]  # fmt: skip
    runs = []
    for i, (scenario, name, gains, observer, variant, seed) in enumerate(plan):
        if scenario.kind == "inner":
            run = run_inner(scenario, name, seed, truncate)
        else:
            overrides = (tuned or {}).get(name) if gains == "tuned" else None
            run = run_outer(scenario, name, gains, seed, truncate, overrides, observer, variant)
        runs.append(run)
        if progress is not None:
            progress(i + 1, len(plan), run)
    return runs


def observer_reading(config: Any) -> str:
    """How ``config``'s observer reads its known input, ``none`` without an observer
    (PX4-PID; NLMPC unless offset-free)."""
    if not getattr(config, "offset_free", True):
        return "none"
    return str(getattr(config, "observer_input", "none"))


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


Groups = dict[tuple[str, str, str], list[BenchRun]]
"""Runs by (controller or variant label, gain set, observer reading), over seeds."""
PAPER_CONTROLLER = "cfo-mcpcc"
"""The controller whose claim the tables test: ≈ 0.55 × the best other's error."""
REPRODUCED_WITHIN = 1.5
"""A ratio to the best baseline counts as the paper's if it is at most this × the paper's."""


def reference_speed(scenario: Scenario) -> float:
    """The fastest the scenario's reference moves, m/s (sampled every 10 ms)."""
    trajectory = scenario.mission.trajectory()
    times = np.arange(0.0, trajectory.duration, 0.01)
    return max(float(np.linalg.norm(trajectory.at(float(t)).velocity)) for t in times)


def _score(scenario: Scenario, group: list[BenchRun]) -> float:
    """The figure a row is ranked on: RMSE (``rmse``) or the 3-D norm of the MAE (``hover``)."""
    if scenario.metric == "rmse":
        return float(_mean(group, "rmse_m"))
    return float(np.linalg.norm(_mean(group, "mae_m")))


def _paper_score(scenario: Scenario, paper: dict[str, Any]) -> float | None:
    if scenario.metric == "rmse":
        return paper.get("rmse_m")
    mae = paper.get("mae_m")
    return float(np.linalg.norm(mae)) if mae else None


def _label(gains: str, reading: str) -> str:
    return gains if reading == "none" else f"{gains} ({reading})"


def verdict(scenario: Scenario, groups: Groups) -> list[str]:
    """Per gain set and reading of ``cfo-mcpcc``: its error over the best baseline's of the
    same gain set beside the paper's ratio — reproduced (at most ``REPRODUCED_WITHIN`` ×
    the paper's ratio, or better), not reproduced (it loses control, or leads by less
    than claimed), or reversed (a baseline does better)."""
    paper = {
        name: score
        for name in CONTROLLERS
        if (score := _paper_score(scenario, {k: v[name] for k, v in scenario.paper.items()
                                             if name in v})) is not None
    }  # fmt: skip
    others = [v for k, v in paper.items() if k != PAPER_CONTROLLER]
    claim = paper[PAPER_CONTROLLER] / min(others) if PAPER_CONTROLLER in paper and others else None
    claimed = f"paper {claim:.2f}" if claim is not None else "the paper gives no ratio"
    lines = []
    for (name, gains, reading), group in groups.items():
        if name != PAPER_CONTROLLER:
            continue
        label = _label(gains, reading)
        lost = [r for r in group if r.lost_control]
        if lost:
            lines.append(f"- {label}: **not reproduced** — {name} lost control "
                         f"({lost[0].reason}).")  # fmt: skip
            continue
        score = _score(scenario, group)
        rivals = _rivals(scenario, groups, gains)
        literal = [(v, n) for v, n in rivals if " + " not in n]
        if not literal:
            lines.append(f"- {label}: no literal baseline kept control.")
            continue
        best, rival = min(literal)
        ratio = score / best
        if ratio > 1.0:
            outcome = "reversed"
        elif claim is None or ratio <= REPRODUCED_WITHIN * claim:
            outcome = "reproduced"
        else:
            outcome = "not reproduced"
        line = (f"- {label}: **{outcome}** — {ratio:.2f} × the best baseline ({rival}, "
                f"{best:.4f} m; {claimed})")  # fmt: skip
        better = [(v, n) for v, n in rivals if " + " in n and v < score]
        if better:
            v, n = min(better)
            line += f"; a labelled variant does better: {n}, {v:.4f} m"
        lines.append(line + ".")
    return lines


def _rivals(scenario: Scenario, groups: Groups, gains: str) -> list[tuple[float, str]]:
    """Every other controller's (and variant's) best score with ``gains``, over its
    readings, among those that kept control in every seed."""
    best: dict[str, float] = {}
    for (n, gs, _reading), g in groups.items():
        if n != PAPER_CONTROLLER and gs == gains and not any(r.lost_control for r in g):
            best[n] = min(best.get(n, math.inf), _score(scenario, g))
    return [(v, n) for n, v in best.items()]


def format_tables(scenarios: list[Scenario], runs: list[BenchRun]) -> str:
    """One paper-style table per scenario: ours beside the paper's, per gain set and
    observer reading (means over seeds; a controller that lost control in any seed says
    so); outer tables also give each row's error over the best baseline's and a verdict
    on the paper's claim."""
    out = []
    for scenario in scenarios:
        mine = [r for r in runs if r.scenario == scenario.name]
        if not mine:
            continue
        groups: Groups = {}
        for r in mine:
            groups.setdefault((r.label or r.controller, r.gains, r.observer_input), []).append(r)
        if scenario.kind == "outer":
            out += _outer_table(scenario, groups)
        else:
            out += _inner_table(scenario, groups)
        out.append("")
    return "\n".join(out)


def _outer_table(scenario: Scenario, groups: Groups) -> list[str]:
    speed = reference_speed(scenario)
    out = [f"## {scenario.name}: {scenario.mission.description} (reference up to {speed:.2f} m/s)"]
    hover = "max |e| x, y, z m / MAE x, y, z m"
    label = "RMSE m (x, y, z)" if scenario.metric == "rmse" else hover
    ranked = "RMSE" if scenario.metric == "rmse" else "‖MAE‖"
    out.append(f"| controller | gains | observer input | {label} | paper | {ranked} / best "
               "literal baseline | f̂ RMS error x, y, z m/s² | |")  # fmt: skip
    out.append("|---|---|---|---|---|---|---|---|")
    best: dict[str, float] = {}
    for gains in {gs for _n, gs, _r in groups}:
        literal = [v for v, n in _rivals(scenario, groups, gains) if " + " not in n]
        if literal:
            best[gains] = min(literal)
    for (name, gains, reading), group in groups.items():
        lost = [r for r in group if r.lost_control]
        note = f"LOST ({lost[0].reason})" if lost else ""
        f_hat = _fmt(_mean(group, "f_hat_rms_error")) if group[0].f_hat_rms_error else "—"
        paper = group[0].paper
        if scenario.metric == "rmse":
            ours = f"{_fmt(_mean(group, 'rmse_m'))} ({_fmt(_mean(group, 'rmse_axes_m'))})"
            theirs = _fmt(paper.get("rmse_m"))
        else:
            ours = f"{_fmt(_mean(group, 'max_err_m'))} / {_fmt(_mean(group, 'mae_m'))}"
            theirs = f"{_fmt(paper.get('max_error_m'))} / {_fmt(paper.get('mae_m'))}"
        ratio = "—" if lost or gains not in best else f"{_score(scenario, group) / best[gains]:.2f}"
        out.append(f"| {name} | {gains} | {reading} | {ours} | {theirs} | {ratio} | {f_hat} "
                   f"| {note} |")  # fmt: skip
    out += ["", f"Verdict on the paper's claim ({PAPER_CONTROLLER} against the best literal "
            "baseline of the same gain set; a row named `controller + …` is a variant given "
            "what the paper does not give it):", *verdict(scenario, groups)]  # fmt: skip
    return out


def _inner_table(scenario: Scenario, groups: Groups) -> list[str]:
    out = [f"## {scenario.name}: {scenario.mission.description}"]
    tunnel = scenario.metric == "loss_level"
    label = "loses control at level" if tunnel else "roll MAE °"
    extra = (" lumped disturbance per level: roll mean / rms, pitch mean / rms, N·m |" if tunnel
             else " roll f̂ error / f_true's rms |")  # fmt: skip
    out.append(f"| inner loop | {label} | paper | f̂ RMS error r, p, y rad/s² |{extra} |")
    out.append("|---|---|---|---|---|---|")
    for (name, _gains, _reading), group in groups.items():
        lost = [r for r in group if r.lost_control]
        note = f"LOST ({lost[0].reason})" if lost else ""
        f_hat = _fmt(_mean(group, "f_hat_rms_error")) if group[0].f_hat_rms_error else "—"
        paper = group[0].paper
        moments = ""
        if not tunnel:
            ours, theirs = _fmt(_mean(group, "roll_mae_deg"), 3), _fmt(paper.get("roll_mae_deg"))
            errors, variation = group[0].f_hat_rms_error, group[0].f_true_variation
            relative = errors[0] / variation[0] if errors and variation else None
            moments = f" {_fmt(relative, 3)} |"
        else:
            level = group[0].loss_level
            ours = str(level) if level else f"none up to {group[0].levels_flown[-1]}"
            theirs, note = _fmt(paper.get("loss_level")), ""
            per_level = zip(group[0].levels_flown, group[0].level_moments, strict=True)
            moments = " " + "; ".join(
                f"{lv}: {rm:.4f} / {rr:.4f}, {pm:.4f} / {pr:.4f}"
                for lv, (rm, rr, pm, pr) in per_level
            )
            moments += " |"
        out.append(f"| {name} | {ours} | {theirs} | {f_hat} |{moments} {note} |")
    return out
