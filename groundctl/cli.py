"""``groundctl``: the ground application's command line."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from typing import Any

from groundctl.control.registry import CONTROLLERS, FLIGHT_CONTROLLERS, ONBOARD
from groundctl.control.types import ConfigError
from labspec.arguments import POSITIVE, whole


def _controller_list(text: str, known_names: tuple[str, ...] = tuple(CONTROLLERS)) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in known_names]
    if unknown:
        known = ", ".join(known_names)
        raise argparse.ArgumentTypeError(
            f"unknown controller(s) {', '.join(unknown)}; known: {known}"
        )
    return names


def _campaign(args: argparse.Namespace) -> int:
    from groundctl.bench.campaign.store import StoreError
    from groundctl.mission.schema import MissionError

    try:
        return _campaign_command(args)
    except (MissionError, StoreError) as err:
        print(f"groundctl campaign: {err}", file=sys.stderr)
        return 2


def _campaign_command(args: argparse.Namespace) -> int:
    from pathlib import Path

    from groundctl.bench.campaign.report import write_report
    from groundctl.bench.campaign.runner import measure_scaling, run_campaign
    from groundctl.bench.campaign.spec import load_campaign
    from groundctl.bench.campaign.store import ResultStore

    if args.target == "report":
        if args.path is None:
            print("groundctl campaign report: name the campaign's output folder", file=sys.stderr)
            return 2
        argv = ["campaign", "report", args.path]
        if args.markdown:
            argv += ["--markdown", args.markdown]
        markdown = Path(args.markdown) if args.markdown else None
        written = write_report(args.path, argv, markdown)
        print(written.read_text(encoding="utf-8"))
        print(f"report: {written}")
        return 0
    scaling = args.target == "scaling"
    if scaling and args.path is None:
        print("groundctl campaign scaling: name the campaign file", file=sys.stderr)
        return 2
    if not scaling and args.path is not None:
        print(f"groundctl campaign: unexpected {args.path!r} after the file", file=sys.stderr)
        return 2
    campaign = load_campaign(args.path if scaling else args.target)
    out = Path(args.out or Path("campaigns") / campaign.name)
    if scaling:
        result = measure_scaling(campaign, args.flights)
        store = ResultStore(out)
        try:
            store.add_scaling(result.flights, result.serial_per_s, result.ray_per_s,
                              result.startup_s)  # fmt: skip
        finally:
            store.close()
        print(f"{result.flights} flights: 2 workers / 1 worker = {result.ratio:.2f}× "
              f"(target ≥ 1.8×); Ray's overhead per flight {result.overhead:+.1%} of the "
              f"plain loop's (target ≤ 10 %); kept in {out}")  # fmt: skip
        return 0
    summary = run_campaign(campaign, out, args.address, args.workers)
    if summary.before == summary.total:
        print(f"nothing to fly: all {summary.total} flights are stored in {out}")
        return 0
    minutes = summary.seconds / 60
    print(f"{summary.flown} flights in {minutes:.1f} min on {summary.workers} CPUs "
          f"({summary.flown / summary.seconds if summary.seconds else 0:.2f} flights/s), "
          f"{summary.lost} lost control; {summary.before + summary.flown} of {summary.total} "
          f"stored in {out}")  # fmt: skip
    return 130 if summary.stopped else 0


def _bench(args: argparse.Namespace) -> int:
    if not (args.scenarios or args.sweeps or args.step_cost or args.realtime or args.latency):
        print(
            "groundctl bench: name scenarios (e.g. wind-path, or 'all') or choose "
            "--sweeps, --step-cost, --realtime, --latency",
            file=sys.stderr,
        )
        return 2
    report: dict[str, list[dict[str, object]]] = {}
    sections: list[str] = []

    def emit(text: str) -> None:
        print(text)
        sections.append(text)

    plots: list[Any] = []
    tuned = None
    if "tuned" in args.gains and (args.scenarios or args.sweeps):
        from groundctl.bench.tuning import tune

        print("Bounded re-tune (feedback × observer bandwidth scales) on the circle:",
              file=sys.stderr)  # fmt: skip
        results = [
            tune(name, truncate=args.truncate,
                 progress=lambda text: print(f"  tune {text}", file=sys.stderr, flush=True))
            for name in (args.controllers or list(CONTROLLERS))
        ]  # fmt: skip
        tuned = {r.controller: r.overrides for r in results}
        report["tuning"] = [dataclasses.asdict(r) for r in results]
        emit("## Bounded re-tune\n\nEach controller's feedback and observer bandwidths "
             "scaled by the same factors from the published values; the best pair on the "
             "still-air circle (`missions/circle.toml`) that keeps control.\n")  # fmt: skip
        emit(format_tuning(results))
    if args.scenarios:
        from groundctl.bench.paper import format_tables, run_bench
        from groundctl.bench.scenarios import all_scenarios, load_scenario
        from groundctl.mission.schema import MissionError

        names = all_scenarios() if args.scenarios == ["all"] else args.scenarios
        try:
            scenarios = [load_scenario(name) for name in names]
        except MissionError as err:
            print(f"groundctl: {err}", file=sys.stderr)
            return 2

        def progress(done: int, total: int, run: Any) -> None:
            if run.lost_control or run.levels_flown:
                result = run.reason
            elif math.isfinite(run.rmse_m):
                result = f"RMSE {run.rmse_m:.4f} m"
            else:
                result = f"roll MAE {run.roll_mae_deg:.3f}°"
            bar = "#" * round(20 * done / total)
            reading = "" if run.observer_input == "none" else f", {run.observer_input}"
            print(
                f"  [{bar:<20}] {done}/{total} {run.scenario} {run.label or run.controller} "
                f"({run.gains}{reading}, seed {run.seed}): {result}",
                file=sys.stderr,
                flush=True,
            )

        runs = run_bench(
            scenarios, args.controllers, args.seeds, tuple(args.gains), args.truncate, progress,
            tuned,
        )  # fmt: skip
        emit(format_tables(scenarios, runs))
        report["scenarios"] = [r.report() for r in runs]
        if args.plots:
            from groundctl.bench.plots import plot_scenarios

            for path in plot_scenarios(scenarios, runs, args.plots):
                print(f"  wrote {path}", file=sys.stderr)
                plots.append(path)
    if args.sweeps:
        from groundctl.bench.sweeps import SWEEPS, format_sweep, plot_sweep, run_sweep

        gains = "tuned" if tuned is not None else "mission"
        for kind in SWEEPS:
            swept = run_sweep(
                kind, args.controllers or list(CONTROLLERS), gains, tuned, args.truncate,
                lambda text: print(f"  sweep {text}", file=sys.stderr, flush=True),
            )  # fmt: skip
            emit(format_sweep(kind, swept))
            report[f"sweep_{kind}"] = [{"value": v, **r.report()} for v, r in swept]
            if args.plots:
                plots.append(plot_sweep(kind, swept, args.plots))
    if args.step_cost:
        from groundctl.bench.step_cost import format_table, measure_step_cost

        costs = []
        for name in args.controllers or list(CONTROLLERS):
            costs.append(measure_step_cost(name, steps=args.steps))
            print(f"  measured {name}", file=sys.stderr, flush=True)
        emit("## Per-step cost of each outer-loop controller (closed loop, circle under wind)\n")
        emit(format_table(costs) + "\n")
        report["step_cost"] = [dataclasses.asdict(c) for c in costs]
    if args.realtime:
        from groundctl.bench.realtime import format_realtime, measure_realtime

        factors = measure_realtime(args.duration, args.repeats)
        emit(f"## Simulated vehicle speed ({args.duration:g} s per case, median of "
             f"{args.repeats})\n")  # fmt: skip
        emit(format_realtime(factors) + "\n")
        report["realtime"] = [dataclasses.asdict(f) for f in factors]
    if args.latency:
        from groundctl.bench.latency import format_latency, measure_latency

        print("  latency: floor, then two loopback circle flights", file=sys.stderr, flush=True)
        measured = measure_latency()
        emit("## Latency and loop timing (loopback, this machine)\n")
        emit(format_latency(measured) + "\n")
        report["latency"] = [dataclasses.asdict(measured)]
    if args.json:
        with open(args.json, "w", encoding="utf-8") as out:
            json.dump(report, out, indent=2)
    if args.markdown:
        from pathlib import Path

        from groundctl.bench.report import write_markdown

        latency_only = args.latency and not (
            args.scenarios or args.sweeps or args.step_cost or args.realtime
        )
        write_markdown(Path(args.markdown), sys.argv[1:], sections, plots, latency_only)
    return 0


def format_tuning(results: list[Any]) -> str:
    """The bounded search's choice per controller."""
    lines = [
        "| controller | feedback × | observer × | RMSE m on the circle | points tried (lost) |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        lost = sum(1 for g in r.grid if g["lost_control"])
        if lost == len(r.grid):  # nothing to choose: "tuned" flies the published setting
            lines.append(
                f"| {r.controller} | — | — | none kept control (tuned = published) | "
                f"{len(r.grid)} ({lost}) |"
            )
            continue
        lines.append(
            f"| {r.controller} | {r.feedback_scale:g} | {r.observer_scale:g} | "
            f"{r.rmse_m:.4f} | {len(r.grid)} ({lost}) |"
        )
    return "\n".join(lines) + "\n"


def format_flight_table(results: list[Any]) -> str:
    """The metrics table ``groundctl fly`` prints: one row per flight."""
    nan = float("nan")
    lines = [
        f"{'controller':<12} {'observer':<9} {'RMSE m':>7} {'predicted':>16} {'MAE x,y,z m':>20} "
        f"{'max |e| x,y,z m':>20} {'late p50/p99 ms':>15} {'mocap→sp p50/p99 ms':>19} "
        f"{'sp→vehicle p50/p99 ms':>21} {'mocap Hz':>8}  result"
    ]
    for r in results:
        m = r.metrics
        mae = ",".join(f"{v:.3f}" for v in m.get("mae_m", [nan] * 3))
        peak = ",".join(f"{v:.3f}" for v in m.get("max_err_m", [nan] * 3))
        late = f"{m.get('loop_late_p50_ms', nan):.2f} / {m.get('loop_late_p99_ms', nan):.2f}"
        to_sp = (f"{m.get('mocap_to_setpoint_p50_ms', nan):.3f} / "
                 f"{m.get('mocap_to_setpoint_p99_ms', nan):.3f}")  # fmt: skip
        to_vehicle = (f"{m.get('setpoint_to_vehicle_p50_ms', nan):.3f} / "
                      f"{m.get('setpoint_to_vehicle_p99_ms', nan):.3f}")  # fmt: skip
        outcome = r.outcome.summary
        predicted = _predicted(m)
        if r.completed and "success" in m:
            outcome += "" if m["success"] else " (missed the success criteria)"
        lines.append(
            f"{m.get('controller', '?'):<12} {m.get('observer_input', '?'):<9} "
            f"{m.get('rmse_m', nan):7.4f} {predicted:>16} {mae:>20} {peak:>20} "
            f"{late:>15} {to_sp:>19} {to_vehicle:>21} {m.get('mocap_rate_hz', nan):8.1f}  {outcome}"
        )
        if "witness_rmse_m" in m:  # the telemetry pose's flight, as mocap saw it
            mae = ",".join(f"{v:.3f}" for v in m["witness_mae_m"])
            peak = ",".join(f"{v:.3f}" for v in m["witness_max_err_m"])
            lines.append(f"{'':<12} {'(mocap)':<9} {m['witness_rmse_m']:7.4f} {'':>16} {mae:>20} "
                         f"{peak:>20}")  # fmt: skip
    return "\n".join(lines)


def _predicted(metrics: dict[str, Any]) -> str:
    """The flight's predicted RMSE: preflight's p50/p95 when it ran, else the loop
    model's along the reference (the feasibility check's), else a dash."""
    p50 = metrics.get("preflight_rmse_p50_m")
    if p50 is not None and math.isfinite(p50):
        return f"{p50:.4f}/{metrics['preflight_rmse_p95_m']:.4f}"
    model = metrics.get("predicted_rmse_m")
    return f"{model:.4f}" if model is not None and math.isfinite(model) else "—"


def _setup(args: argparse.Namespace) -> Any:
    """Where and how to fly, from the shared options (fly, identify)."""
    from pathlib import Path

    from groundctl.mission.vehicle_model import load_vehicle_model
    from groundctl.runtime.session import FlightSetup

    return FlightSetup(
        sim=args.sim, connect_url=args.connect, mocap_url=args.mocap,
        log_root=Path(args.log_dir), position_source=args.position_source, inner=args.inner,
        sim_vehicle=args.vehicle, force=getattr(args, "force", False),
        tick=getattr(args, "tick", "auto"),
        vehicle_model=load_vehicle_model(args.model) if args.model else None,
        frame=mocap_frame(args), skip_gates=frozenset(args.skip_gate), gate_wait=args.gate_wait,
        ulog=not args.no_ulog,
    )  # fmt: skip


def _fly(args: argparse.Namespace) -> int:
    from groundctl.mission.schema import MissionError
    from groundctl.runtime.flight import FlightRefusedError
    from groundctl.runtime.session import fly_command

    try:
        mission = _fly_mission(args)
        setup = _setup(args)
    except MissionError as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 2
    controllers = args.controllers or ([args.controller] if args.controller else None)
    controllers = controllers or [mission.controller]
    predictions = {}
    if args.preflight:
        found = _fly_preflight(args, mission, setup, controllers)
        if found is None:
            return 2
        predictions = found
    try:
        results = fly_command(mission, setup, controllers)
    except (MissionError, FlightRefusedError) as err:  # before arming
        print(f"groundctl: {err}", file=sys.stderr)
        return 2
    except (ConnectionError, RuntimeError, OSError) as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 1
    for r in results:
        ahead = predictions.get(r.metrics.get("controller"))
        if ahead is not None:
            r.metrics |= {"preflight_rmse_p50_m": ahead.rmse_p50,
                          "preflight_rmse_p95_m": ahead.rmse_p95,
                          "preflight_loss": ahead.loss_probability,
                          "preflight_loss_interval": list(ahead.interval)}  # fmt: skip
    print(f"{mission.name}: {mission.description}")
    window = mission.tracking_window()
    print(f"tracking scored over t = {window[0]:.1f}..{window[1]:.1f} s of mission time")
    print(format_flight_table(results))
    for r in results:
        print(f"  {r.metrics.get('controller', '?')}: {r.folder}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as out:
            json.dump([r.metrics for r in results], out, indent=2)
    return flight_exit_code(results)


def _fly_preflight(
    args: argparse.Namespace, mission: Any, setup: Any, controllers: list[str]
) -> dict[str, Any] | None:
    """``fly --preflight``: the preflight campaign per controller; None (said why) when
    one is above ``--max-loss`` or it cannot run."""
    from groundctl.bench.preflight import preflight
    from groundctl.runtime.session import known_vehicle

    _, vehicle = known_vehicle(mission, setup)
    if vehicle is None or vehicle.attitude_loop is None:
        print("groundctl: --preflight flies the vehicle file's attitude loop: give --model FILE "
              "(groundctl identify writes one)", file=sys.stderr)  # fmt: skip
        return None
    print(f"preflight: {args.preflight_flights} lockstep flights per controller on "
          f"{vehicle.source} …", file=sys.stderr, flush=True)  # fmt: skip
    found = preflight(mission, vehicle, controllers, args.preflight_flights)
    refused = []
    for prediction in found:
        print(f"  preflight {prediction.describe()}", file=sys.stderr)
        if not prediction.flights or prediction.loss_probability > args.max_loss:
            refused.append(prediction.controller)
    if refused:
        print(f"groundctl: Refused before arming: {', '.join(refused)} lost control in more "
              f"than {args.max_loss:.1%} of the preflight flights (--max-loss), or none flew",
              file=sys.stderr)  # fmt: skip
        return None
    return {p.controller: p for p in found}


def _preflight(args: argparse.Namespace) -> int:
    import os
    import platform
    import time

    from groundctl.bench.preflight import left_out, mission_wind, preflight

    loaded = _mission_and_loop(args)
    if loaded is None:
        return 2
    mission, vehicle = loaded
    names = args.controllers or [mission.controller]
    wind = mission_wind(mission)
    print(f"{mission.name} on {vehicle.source}: {args.flights} lockstep flights per controller, "
          f"hover thrust ±10 %, ω_n ±15 %, delay ±10 ms, mocap noise and dropout, wind up to "
          f"{wind:.1f} m/s")  # fmt: skip
    for summary in left_out(mission):
        print(f"  left out (a vehicle file has no rigid body for it): {summary}")
    started = time.perf_counter()
    found = preflight(mission, vehicle, names, args.flights, args.seed, args.workers,
                      not args.plain)  # fmt: skip
    for prediction in found:
        print(f"  {prediction.describe()}")
    print(f"  {time.perf_counter() - started:.1f} s on {platform.node()} ({os.cpu_count()} cores)")
    if args.json:
        rows = [row for p in found for row in p.rows]
        with open(args.json, "w", encoding="utf-8") as out:
            json.dump(rows, out, indent=1)
    return 0


def _profile(args: argparse.Namespace) -> int:
    from pathlib import Path

    from groundctl.bench.profile import cases, markdown, profile_case, record

    profiles = []
    for case in cases():
        found = profile_case(case)
        profiles.append(found)
        print(f"{found.case}: {found.factor:.0f}× real time")
        for part, us in found.parts_us_per_s.items():
            print(f"  {part:<34} {us:>10,.0f} µs per simulated s")
    history = Path(args.history)
    record(history, args.label, profiles)
    command = f"groundctl profile --label LABEL --history {args.history} --markdown {args.markdown}"
    Path(args.markdown).write_text(markdown(json.loads(history.read_text()), command))
    print(f"wrote {args.markdown} ({history})")
    return 0


def _fly_mission(args: argparse.Namespace) -> Any:
    """The mission ``fly`` flies: the file, or one made around ``--trajectory``."""
    from groundctl.mission.schema import MissionError, load_mission
    from groundctl.mission.trajectory_file import trajectory_mission

    if args.trajectory is None:
        if args.mission is None:
            raise MissionError("give a mission file, or --trajectory FILE")
        return load_mission(args.mission)
    base = load_mission(args.mission) if args.mission else None
    mission, said = trajectory_mission(args.trajectory, args.frame, args.time_scale, base)
    print(f"{mission.name}: {said}", file=sys.stderr)
    return mission


EXIT_YIELDED = 3
"""``groundctl fly``'s exit code when another source took the vehicle (and groundctl's
guard had not stopped the flight): neither completed (0) nor lost (1)."""


def flight_exit_code(results: list[Any]) -> int:
    """0: every flight completed; 1: one lost control, was aborted, killed or failed;
    :data:`EXIT_YIELDED`: one was taken by another source."""
    if results and all(r.completed for r in results):
        return 0
    if any(r.yielded for r in results) and all(r.completed or r.yielded for r in results):
        return EXIT_YIELDED
    return 1


def _identify(args: argparse.Namespace) -> int:
    import math
    from pathlib import Path

    from groundctl.control.identification import design_excitation
    from groundctl.mission.schema import MissionError
    from groundctl.runtime.flight import FlightRefusedError
    from groundctl.runtime.identify import (
        EXCITATION_START,
        identification_mission,
        identify_from_log,
        write_results,
    )
    from groundctl.runtime.session import fly_command

    try:
        excitation = design_excitation(EXCITATION_START, math.radians(args.tilt), args.thrust)
        mission = identification_mission(excitation)
        setup = _setup(args)
        if setup.vehicle_model is not None:  # the loop is what is being measured
            held = dataclasses.replace(setup.vehicle_model, attitude_loop=None)
            setup = dataclasses.replace(setup, vehicle_model=held)
    except (MissionError, ConfigError) as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 2
    vehicle = f"sim-bridge ({args.vehicle}, {args.inner} inner loop)" if args.sim else args.connect
    try:
        (result,) = fly_command(mission, setup, [mission.controller], excitation=excitation)
    except (MissionError, FlightRefusedError) as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 2
    except (ConnectionError, RuntimeError, OSError) as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 1
    if not result.completed:
        print(f"groundctl identify: the hover did not complete ({result.reason}); "
              f"log {result.folder}", file=sys.stderr)  # fmt: skip
        return 1
    out = Path(args.out)
    found = identify_from_log(result.folder, excitation, out.stem)
    write_results(found, result.folder, out, vehicle)
    print(f"{out.stem}: {found.summary()}")
    print(f"  vehicle file {out}; Bode plot {result.folder / 'identification.png'}")
    print(f"  next: groundctl check MISSION --model {out}")
    return 0


def _mission_and_loop(args: argparse.Namespace) -> tuple[Any, Any] | None:
    """The mission and the vehicle file of ``check`` and ``tune`` (None: said why)."""
    from groundctl.mission.schema import MissionError, load_mission
    from groundctl.mission.vehicle_model import load_vehicle_model

    try:
        mission = load_mission(args.mission)
        vehicle = load_vehicle_model(args.model)
    except MissionError as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return None
    if vehicle.attitude_loop is None:
        print(f"groundctl: {args.model} has no [attitude_loop]: run groundctl identify",
              file=sys.stderr)  # fmt: skip
        return None
    return mission, vehicle


def _check(args: argparse.Namespace) -> int:
    from groundctl.control import stability
    from groundctl.control.filters import VelocityFilter
    from groundctl.mission.feasibility import check_feasibility

    loaded = _mission_and_loop(args)
    if loaded is None:
        return 2
    mission, vehicle = loaded
    path = (stability.TELEMETRY_PATH if args.position_source == "telemetry"
            else stability.MeasurementPath())  # fmt: skip
    print(f"{mission.name} on {vehicle.source}: {vehicle.attitude_loop.describe()}")
    ok = True
    for name in args.controllers or list(CONTROLLERS):
        config = mission.config_for(name)
        rate = mission.rate_hz or CONTROLLERS[name].rate_hz
        plant = stability.Plant(vehicle.known_model(), vehicle.attitude_loop, rate, path,
                                VelocityFilter)  # fmt: skip
        try:
            report = stability.check(name, config, plant)
        except ConfigError as err:
            print(f"  {name}: cannot run at {rate:g} Hz: {err}")
            ok = False
            continue
        print(f"  {report.describe()}")
        ok = ok and report.ok
    found = check_feasibility(mission, vehicle.hover_thrust, vehicle.attitude_loop,
                              args.controllers or [mission.controller], path=path)  # fmt: skip
    print("feasibility (the reference from the origin against the vehicle's limits):")
    for line in found.describe():
        print(line)
    if found.refused:
        print(f"refused: {found.refusal()}")
    if not ok:
        print(f"gains that meet the margins, ready to fly: groundctl tune {args.mission} "
              f"--model {args.model} --write tuned.toml")  # fmt: skip
    return 0 if ok and not found.refused else 1


def _margins(report: Any) -> str:
    """``56°/7.2 dB; 34°/11.9 dB`` (horizontal; vertical), or what is wrong."""
    if report is None:
        return "cannot run"
    parts = []
    for axis in report.axes:
        if not (axis.judged and axis.stable):
            parts.append("UNSTABLE" if axis.judged else "cannot judge")
        else:
            gm = "∞" if math.isinf(axis.gain_margin_db) else f"{axis.gain_margin_db:.1f} dB"
            parts.append(f"{axis.phase_margin_deg:.0f}°/{gm}")
    return "; ".join(parts)


def _tune(args: argparse.Namespace) -> int:
    from pathlib import Path

    from groundctl.control import stability
    from groundctl.control.filters import VelocityFilter
    from groundctl.control.tune import (
        DELAY_UNCERTAINTY,
        LATENCY_UNCERTAINTY,
        UNCERTAINTY_FLOOR,
        scale_text,
        tune,
    )
    from groundctl.mission.schema import load_mission
    from groundctl.mission.writer import with_gains
    from groundctl.runtime.flight import loop_rate, tick_mode

    loaded = _mission_and_loop(args)
    if loaded is None:
        return 2
    mission, vehicle = loaded
    telemetry = args.position_source == "telemetry"
    path = dataclasses.replace(
        stability.TELEMETRY_PATH if telemetry else stability.MeasurementPath(),
        pose_rate_hz=args.pose_rate,
    )
    start = (0.0, 0.0, 0.0)
    trajectory, window = mission.trajectory(start), mission.tracking_window()
    print(f"{mission.name} on {vehicle.source}: {vehicle.attitude_loop.describe()}")
    spread = max(UNCERTAINTY_FLOOR, vehicle.fit_error if math.isfinite(vehicle.fit_error) else 0)
    print(f"margins needed {stability.MIN_PHASE_MARGIN_DEG:g}° / "
          f"{stability.MIN_GAIN_MARGIN_DB:g} dB (horizontal; vertical), on the loop and with "
          f"its gain ±{spread:.0%}, its ω_n −{spread:.0%} with {DELAY_UNCERTAINTY * 1e3:.0f} "
          f"ms more delay and the poses {LATENCY_UNCERTAINTY * 1e3:.0f} ms later (the "
          f"identification's fit error, the stream); tracking predicted over t = "
          f"{window[0]:.1f}..{window[1]:.1f} s through the same loop model")  # fmt: skip
    rows, gains = [], {}
    for name in args.controllers or [mission.controller]:
        spec = CONTROLLERS[name]
        if spec.onboard:
            print(f"  {name}: the vehicle's own controller, nothing of groundctl's to tune")
            continue
        mode, _ = tick_mode("auto", args.position_source, False, spec.rate_hz, args.pose_rate)
        rate = loop_rate(mode, args.pose_rate, mission, spec.rate_hz)
        plant = stability.Plant(vehicle.known_model(), vehicle.attitude_loop, rate, path,
                                VelocityFilter)  # fmt: skip
        say = (
            (lambda text: print(f"  {text}", file=sys.stderr, flush=True)) if args.verbose else None
        )
        tuned = tune(name, mission.config_for(name), plant, trajectory, window, say,
                     vehicle.fit_error)  # fmt: skip
        before = tuned.before_prediction.rmse if tuned.before_prediction else math.nan
        kept = _margins(tuned.before) + ("" if tuned.before_robust else " (not on the corners)")
        if tuned.best is None:
            rows.append((name, kept, "none of its family meets them", "",
                         f"{before:.4f} → —"))  # fmt: skip
            continue
        best = tuned.best
        scales = scale_text(best.scale, best.position)
        gains[name] = best.overrides | {
            "why": f"groundctl tune on {Path(args.model).name}: {scales} of "
            f"the mission's gains keeps {_margins(best.report)}, predicted RMSE "
            f"{best.prediction.rmse:.4f} m"
        }
        predicted = f"{before:.4f} → {best.prediction.rmse:.4f}"
        rows.append((name, kept, _margins(best.report),
                     scales, predicted))  # fmt: skip
    heads = ("controller", "margins before", "margins after", "scales of the mission's gains",
             "predicted RMSE m")  # fmt: skip
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(heads)] if rows else []
    for line in [heads, *rows]:
        print("  " + "  ".join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)))
    if args.write and gains:
        out = Path(args.write)
        header = (f"{mission.name}, tuned by groundctl tune on {args.model}: every gain set "
                  f"below keeps {stability.MIN_PHASE_MARGIN_DEG:g}° / "
                  f"{stability.MIN_GAIN_MARGIN_DB:g} dB on its attitude loop.\n"
                  f"From {args.mission}; fly it with: groundctl fly {out}")  # fmt: skip
        out.write_text(with_gains(Path(mission.source), gains, out, Path(args.model), header),
                       encoding="utf-8")  # fmt: skip
        load_mission(out)  # what was written reads back
        print(f"wrote {out}: groundctl fly {out}")
    return 0 if len(gains) == len(rows) else 1


def _lab_check(args: argparse.Namespace) -> int:
    import asyncio

    from groundctl.runtime.lab_check import lab_check

    def say(text: str) -> None:
        print(text, flush=True)

    try:
        return asyncio.run(lab_check(args.connect, args.mocap, mocap_frame(args), args.still,
                                     args.turn, args.declination, say, args.timeout,
                                     not args.no_forward))  # fmt: skip
    except (ConnectionError, OSError) as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 2


def _lab_params(args: argparse.Namespace) -> int:
    import asyncio

    from labspec.lab_params import VISION_LAB, qgc_parameter_file

    for p in VISION_LAB:
        value = f"{int(p.value)}" if p.integer else f"{p.value:g}"
        print(f"  {p.name:<17} {value:>6}  {p.why}{' (reboot)' if p.reboot else ''}")
    if args.write:
        with open(args.write, "w", encoding="utf-8") as out:
            out.write(qgc_parameter_file())
        print(f"wrote {args.write} (QGroundControl: Parameters → Tools → Load from file)")
    if not args.set:
        return 0
    from groundctl.link.vehicle import VehicleLink
    from groundctl.runtime.session import connect

    async def set_all() -> bool:
        async with connect(args.connect, args.timeout) as system:
            link = VehicleLink(system, lambda text: print(f"  {text}"))
            results = [await link.set_param(p.name, p.value, p.integer) for p in VISION_LAB]
        return all(r.ok for r in results)

    try:
        ok = asyncio.run(set_all())
    except ConnectionError as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 1
    print("set; reboot the vehicle so that EKF2 starts on vision" if ok else "some were refused")
    return 0 if ok else 1


def _demo(args: argparse.Namespace) -> int:
    from groundctl.bench.design_model import STEADY_WIND, circle, fly_design_model

    print(f"A 1 m circle at 0.5 rad/s under a steady disturbance {STEADY_WIND.tolist()} m/s²,")
    print("on the paper's design model (eq. 1, ideal attitude loop), every controller at")
    print("its published settings. Flying the 6-DOF sim over MAVLink and mocap comes with the")
    print("console; this run exercises the control library alone.\n")
    print(f"{'controller':<12} {'RMSE m':>8} {'max |e| m':>10}   summary")
    for name in args.controllers:
        flight = fly_design_model(name, args.duration, lambda t: STEADY_WIND, circle)
        tail = flight.errors[len(flight.errors) // 2 :]
        peak = float(abs(tail).max())
        print(f"{name:<12} {flight.rmse():8.4f} {peak:10.4f}   {CONTROLLERS[name].summary}")
    return 0


def _console(args: argparse.Namespace) -> int:
    from pathlib import Path

    from groundctl.console.app import ConsoleApp, ConsoleScript
    from groundctl.console.process import RuntimeProcess
    from groundctl.mission.schema import MissionError, load_mission
    from groundctl.mission.vehicle_model import load_vehicle_model

    if args.sim and args.connect_given:
        print("groundctl console: --sim starts its own vehicle; drop --connect", file=sys.stderr)
        return 2
    try:
        mission = load_mission(args.fly) if args.fly else None
    except MissionError as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 2
    script = ConsoleScript(
        mission, args.controller, Path(args.screenshot) if args.screenshot else None,
        args.screenshot_at, args.quit_after_flight,
    )  # fmt: skip
    try:
        vehicle_model = load_vehicle_model(args.model) if args.model else None
    except MissionError as err:
        print(f"groundctl: {err}", file=sys.stderr)
        return 2
    runtime = RuntimeProcess(
        args.connect, args.mocap, Path(args.log_dir), args.position_source,
        sim_vehicle=args.vehicle if args.sim else None, inner=args.inner,
        vehicle_model=vehicle_model,
    )  # fmt: skip
    runtime.start()
    app = ConsoleApp(runtime, Path(args.missions), auto_connect=not args.no_connect,
                     refresh_s=1.0 / args.refresh_hz, script=script)  # fmt: skip
    app.run(headless=args.headless)
    flight = runtime.flight
    if flight is not None and flight.result is not None:
        print(f"{flight.mission} with {flight.controller}: {flight.result.reason}; "
              f"log {flight.result.folder}")  # fmt: skip
    return 0


DEFAULT_CONNECT = "udpin://127.0.0.1:14540"
DEFAULT_MOCAP = "natnet://127.0.0.1"


def _vehicle_options(parser: argparse.ArgumentParser) -> None:
    """Where the vehicle and its pose come from, and where the logs go (fly, console)."""
    parser.add_argument(
        "--connect", default=None, metavar="URL",
        help=f"MAVSDK URL of the vehicle (default: {DEFAULT_CONNECT})",
    )  # fmt: skip
    parser.add_argument(
        "--mocap", default=None, metavar="URL",
        help="natnet://, optitrack://, vicon://, qualisys:// or vrpn://HOST, forwarded to "
        f"the vehicle (default: {DEFAULT_MOCAP} when mocap is the pose source; none with "
        "--position-source telemetry, unless given)",
    )  # fmt: skip
    parser.add_argument(
        "--position-source", choices=("mocap", "telemetry"), default="mocap",
        help="close the loop on mocap (default) or the vehicle's LOCAL_POSITION_NED (its "
        "EKF2, fused from the mocap forwarded with --mocap, or its own GPS without)",
    )  # fmt: skip
    parser.add_argument("--log-dir", default="logs", help="where flight folders go (default: logs)")
    parser.add_argument(
        "--model", metavar="FILE",
        help="vehicle file (groundctl identify): hover thrust and attitude loop, checked "
        "against before arming (default: the mission's, else its simulated airframe)",
    )  # fmt: skip
    parser.add_argument(
        "--inner", choices=("cfo", "ieso", "px4"), default="cfo",
        help="with --sim: sim-bridge's inner loop (px4: PX4's attitude P + rate PID)",
    )  # fmt: skip


def _frame_options(parser: argparse.ArgumentParser) -> None:
    """How the mocap's poses become NED (fly, identify, lab-check)."""
    from labspec.frames import WORLDS

    parser.add_argument(
        "--mocap-frame", choices=list(WORLDS), default="motive-y-up",
        help="the mocap's axes: motive-y-up (Motive's default), z-up-enu, z-up-flu, ned "
        "(default: motive-y-up; the gates name the one that fits when it is wrong)",
    )  # fmt: skip
    parser.add_argument(
        "--mocap-yaw", type=_degrees, default=0.0, metavar="DEG",
        help="the mocap world's forward axis DEG about down from the mission's north",
    )  # fmt: skip
    parser.add_argument(
        "--mocap-body-yaw", type=_degrees, default=0.0, metavar="DEG",
        help="the rigid body's forward axis DEG right of the vehicle's nose",
    )  # fmt: skip


def _frame_and_gate_options(parser: argparse.ArgumentParser) -> None:
    """The mocap's frame, the gates before arming and PX4's log (fly, identify)."""
    from groundctl.runtime.flight import GATE_WAIT, SKIPPABLE_GATES

    _frame_options(parser)
    parser.add_argument(
        "--skip-gate", action="append", default=[], choices=list(SKIPPABLE_GATES),
        metavar="NAME", help=f"arm although this gate fails (repeatable; said in events.log): "
        f"{', '.join(SKIPPABLE_GATES)}",
    )  # fmt: skip
    parser.add_argument(
        "--no-ulog", action="store_true",
        help="do not download PX4's own log of the flight (px4.ulg) into its folder",
    )  # fmt: skip
    parser.add_argument(
        "--gate-wait", type=_seconds, default=GATE_WAIT, metavar="S",
        help=f"s a failing gate may take to pass before the flight is refused (default "
        f"{GATE_WAIT:g})",
    )  # fmt: skip


def _degrees(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of degrees") from None
    if not -360.0 <= value <= 360.0:
        raise argparse.ArgumentTypeError(f"{value:g}° is outside -360..360")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not 0.0 <= value <= 600.0:
        raise argparse.ArgumentTypeError(f"{value:g} s is outside 0..600")
    return value


def mocap_frame(args: argparse.Namespace) -> Any:
    """The frame convention the options name."""
    from groundctl.control.rotations import quat_from_euler
    from labspec.frames import FrameConvention

    align = quat_from_euler(0.0, 0.0, math.radians(args.mocap_body_yaw))
    return FrameConvention(args.mocap_frame, math.radians(args.mocap_yaw),
                           tuple(float(v) for v in align))  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="groundctl",
        description="Offboard CFO-MCPCC flight control for PX4 quadrotors in mocap labs.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    everyone = ",".join(CONTROLLERS)

    bench = commands.add_parser(
        "bench", help="the paper's experiments and performance figures, every controller"
    )
    bench.add_argument(
        "scenarios", nargs="*", metavar="SCENARIO",
        help="scenario names (missions/paper/NAME.toml), files, or 'all'",
    )  # fmt: skip
    bench.add_argument("--seeds", type=whole(1, 1000), default=1, help="seeds per run (default: 1)")
    bench.add_argument("--plots", metavar="DIR", help="write one PNG per scenario into DIR")
    bench.add_argument(
        "--sweeps", action="store_true",
        help="RMSE against wind speed (wind-path) and payload mass (payload-path)",
    )  # fmt: skip
    bench.add_argument(
        "--markdown", metavar="FILE", help="also write every table (and the plots) as Markdown"
    )
    bench.add_argument(
        "--gains", type=lambda t: [g for g in t.split(",") if g], default=["published", "mission"],
        help="gain sets: published (Tables 2-4, PX4's), mission (the file's), tuned (a "
        "bounded search, identical for all); default published,mission",
    )  # fmt: skip
    bench.add_argument(
        "--truncate", type=POSITIVE, default=None, metavar="S",
        help="fly only the first S seconds of each scenario (a quick check)",
    )  # fmt: skip
    bench.add_argument(
        "--step-cost",
        action="store_true",
        help="per-step cost (µs, median and p99) of each outer-loop controller",
    )
    bench.add_argument(
        "--realtime",
        action="store_true",
        help="real-time factor of the simulated vehicle (hover and position hold)",
    )
    bench.add_argument(
        "--latency",
        action="store_true",
        help="mocap → setpoint → vehicle latency and loop lateness in loopback flights, "
        "both tick modes, with the floor (UDP echo, MAVSDK set_attitude, idle deadlines)",
    )
    bench.add_argument(
        "--duration",
        type=POSITIVE,
        default=60.0,
        help="simulated seconds per --realtime case (default: 60)",
    )
    bench.add_argument(
        "--repeats",
        type=whole(1, 1000),
        default=3,
        help="--realtime runs per case, median (default: 3)",
    )
    bench.add_argument(
        "--controllers",
        type=_controller_list,
        default=None,
        help=f"comma-separated names (default: every one a scenario compares; {everyone})",
    )
    bench.add_argument(
        "--steps",
        type=whole(1, 10_000_000),
        default=10_000,
        help="timed steps per controller (default: 10000)",
    )
    bench.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    bench.set_defaults(run=_bench)

    fly = commands.add_parser("fly", help="fly a mission offboard (on sim-bridge with --sim)")
    fly.add_argument(
        "mission", nargs="?", default=None,
        help="a mission file, e.g. missions/circle.toml; with --trajectory, the controller, "
        "gains, vehicle and guard it flies the file with",
    )  # fmt: skip
    fly.add_argument(
        "--trajectory", metavar="FILE",
        help="fly a trajectory file (sampled CSV or uav_trajectories polynomials): take off "
        "to its first point, fly it, land; the geofence is its extent plus 1 m",
    )  # fmt: skip
    fly.add_argument(
        "--frame",
        choices=("ned", "enu"),
        default=None,
        help="the trajectory file's frame (default: CSV ned, polynomials enu)",
    )
    fly.add_argument("--time-scale", type=float, default=1.0,
                     help="fly the trajectory file this many times slower (Crazyswarm's "
                     "timescale)")  # fmt: skip
    fly.add_argument("--sim", action="store_true", help="start sim-bridge in loopback and fly it")
    _vehicle_options(fly)
    _frame_and_gate_options(fly)
    fly.add_argument(
        "--vehicle", default=None, metavar="NAME|FILE",
        help="with --sim: sim-bridge's airframe instead of the mission's (e.g. px4-sih)",
    )  # fmt: skip
    onboard = "; ".join(f"{name}: {spec.summary}" for name, spec in ONBOARD.items())
    fly.add_argument(
        "--controller", choices=list(FLIGHT_CONTROLLERS), default=None, metavar="NAME",
        help=f"fly this controller instead of the mission's ({everyone}; {onboard})",
    )  # fmt: skip
    fly.add_argument(
        "--controllers", type=lambda text: _controller_list(text, tuple(FLIGHT_CONTROLLERS)),
        default=None, help="comma-separated controllers, one flight each",
    )  # fmt: skip
    fly.add_argument(
        "--tick", choices=("auto", "mocap", "fixed"), default="auto",
        help="run the controller on every new pose as it is decoded (mocap), or at the "
        "mission's rate on precise deadlines (fixed); auto: mocap where mocap is the pose "
        "source and the controller's rate is not above the pose rate",
    )  # fmt: skip
    fly.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    fly.add_argument(
        "--preflight", action="store_true",
        help="first fly the mission's preflight campaign on the vehicle file (groundctl "
        "preflight); refuse above --max-loss; the table puts its RMSE p50/p95 beside the flown",
    )  # fmt: skip
    fly.add_argument("--max-loss", type=float, default=0.01, metavar="P",
                     help="with --preflight: the largest share of its flights that may lose "
                     "control (default 0.01)")  # fmt: skip
    fly.add_argument(
        "--preflight-flights",
        type=whole(1),
        default=40,
        metavar="N",
        help="with --preflight: flights per controller (default 40)",
    )
    fly.add_argument(
        "--force", action="store_true",
        help="fly even when the stability check predicts too little margin",
    )  # fmt: skip
    fly.set_defaults(run=_fly)

    identify = commands.add_parser(
        "identify",
        help="hover with bounded excitations, fit the attitude loop and hover thrust, "
        "write a vehicle file",
    )
    identify.add_argument("--sim", action="store_true", help="identify sim-bridge in loopback")
    _vehicle_options(identify)
    _frame_and_gate_options(identify)
    identify.add_argument("--vehicle", default="standard", help="sim-bridge preset (--sim)")
    identify.add_argument(
        "--out", default="vehicle.toml", metavar="FILE", help="vehicle file to write"
    )
    identify.add_argument(
        "--tilt", type=POSITIVE, default=4.0, metavar="DEG", help="peak tilt excitation (4)"
    )
    identify.add_argument(
        "--thrust", type=POSITIVE, default=0.04, metavar="X",
        help="peak thrust excitation, normalised (0.04)",
    )  # fmt: skip
    identify.set_defaults(run=_identify)

    check = commands.add_parser(
        "check",
        help="every controller's stability margins on a vehicle file's attitude loop, and "
        "the mission's reference against the vehicle's limits",
    )
    check.add_argument("mission", help="the mission whose gains to check")
    check.add_argument("--model", required=True, metavar="FILE", help="vehicle file")
    check.add_argument("--position-source", choices=("mocap", "telemetry"), default="mocap")
    check.add_argument(
        "--controllers", type=_controller_list, default=None,
        help=f"comma-separated names (default: {everyone})",
    )  # fmt: skip
    check.set_defaults(run=_check)

    pre = commands.add_parser(
        "preflight",
        help="lockstep flights of a mission on its vehicle file's identified loop, with the "
        "identification's and the lab's uncertainty: P(lost control) and the RMSE tail",
    )
    pre.add_argument("mission", help="the mission to fly")
    pre.add_argument("--model", required=True, metavar="FILE", help="vehicle file")
    pre.add_argument(
        "--controllers", type=lambda text: _controller_list(text, tuple(FLIGHT_CONTROLLERS)),
        default=None, help="comma-separated names (default: the mission's)",
    )  # fmt: skip
    pre.add_argument("--flights", type=whole(1), default=40, help="per controller (default 40)")
    pre.add_argument("--seed", type=int, default=2026, help="every flight's draw derives from it")
    pre.add_argument("--workers", type=int, default=None, help="Ray CPUs (default: every core)")
    pre.add_argument("--plain", action="store_true", help="one flight after another, no Ray")
    pre.add_argument("--json", metavar="FILE", help="every flight's draw and result")
    pre.set_defaults(run=_preflight)

    prof = commands.add_parser(
        "profile",
        help="where a lockstep flight's time goes, part by part (µs per simulated second); "
        "kept under a label in a JSON history, written as docs/performance.md",
    )
    prof.add_argument("--label", required=True, help="the change this run measures")
    prof.add_argument("--history", default="docs/performance.json", metavar="FILE")
    prof.add_argument("--markdown", default="docs/performance.md", metavar="FILE")
    prof.set_defaults(run=_profile)

    lab = commands.add_parser(
        "lab-check",
        help="the mocap against the vehicle on the ground and turned by hand: frame, "
        "heading, body alignment, vision delay, EKF2 settings; never arms",
    )
    lab.add_argument("--connect", default=DEFAULT_CONNECT, metavar="URL", help="MAVSDK URL")
    lab.add_argument("--mocap", default=DEFAULT_MOCAP, metavar="URL", help="the mocap system")
    _frame_options(lab)
    lab.add_argument("--still", type=_seconds, default=5.0, metavar="S",
                     help="s on the ground, still (default 5)")  # fmt: skip
    lab.add_argument("--turn", type=_seconds, default=25.0, metavar="S",
                     help="s turned by hand, 0: no turn (default 25)")  # fmt: skip
    lab.add_argument("--declination", type=_degrees, default=0.0, metavar="DEG",
                     help="the lab's magnetic declination, east positive (default 0)")  # fmt: skip
    lab.add_argument("--timeout", type=_seconds, default=60.0, metavar="S")
    lab.add_argument(
        "--no-forward", action="store_true",
        help="another program forwards the mocap to the vehicle (lab-check beside a flight "
        "on a second link): only listen",
    )  # fmt: skip
    lab.set_defaults(run=_lab_check)

    tune = commands.add_parser(
        "tune",
        help="the gains of each controller's family that keep the margins with the best "
        "predicted tracking on the mission; --write a mission ready to fly",
    )
    tune.add_argument("mission", help="the mission to tune for")
    tune.add_argument("--model", required=True, metavar="FILE", help="vehicle file (identify)")
    tune.add_argument(
        "--controllers", type=_controller_list, default=None,
        help="comma-separated names (default: the mission's controller)",
    )  # fmt: skip
    tune.add_argument("--position-source", choices=("mocap", "telemetry"), default="mocap")
    tune.add_argument(
        "--pose-rate", type=float, default=120.0, metavar="HZ",
        help="the pose stream's rate the flight will tick on (default 120)",
    )  # fmt: skip
    tune.add_argument("--write", metavar="OUT.toml", help="write the tuned mission here")
    tune.add_argument("--verbose", action="store_true", help="say every gain set measured")
    tune.set_defaults(run=_tune)

    console = commands.add_parser(
        "console", help="the operator console (Textual); --sim flies sim-bridge in loopback"
    )
    console.add_argument(
        "--sim", action="store_true", help="start sim-bridge in loopback, with a disturbance panel"
    )
    _vehicle_options(console)
    console.add_argument("--vehicle", default="standard", help="sim-bridge preset (--sim)")
    console.add_argument("--missions", default="missions", help="mission folder to pick from")
    console.add_argument(
        "--no-connect", action="store_true", help="wait for the c key instead of connecting"
    )
    console.add_argument(
        "--refresh-hz", type=POSITIVE, default=5.0, help="screen redraws a second (default 5)"
    )
    console.add_argument("--fly", metavar="MISSION", help="start this mission once READY")
    console.add_argument(
        "--controller", choices=list(CONTROLLERS), default=None, metavar="NAME",
        help="with --fly: this controller instead of the mission's",
    )  # fmt: skip
    console.add_argument("--screenshot", metavar="SVG", help="save the screen during --fly")
    console.add_argument(
        "--screenshot-at", type=POSITIVE, default=20.0, metavar="S",
        help="mission time of --screenshot (default: 20 s)",
    )  # fmt: skip
    console.add_argument(
        "--quit-after-flight", action="store_true", help="quit once the --fly flight has ended"
    )
    console.add_argument(
        "--headless", action="store_true", help="draw nothing (scripted runs without a terminal)"
    )
    console.set_defaults(run=_console)

    lab = commands.add_parser(
        "lab-params", help="PX4's EKF2 settings for a mocap lab (vision only): show, write, set"
    )
    lab.add_argument("--write", metavar="FILE", help="as a QGroundControl .params file")
    lab.add_argument("--set", action="store_true", help="set them on the vehicle at --connect")
    lab.add_argument("--connect", default=DEFAULT_CONNECT, metavar="URL")
    lab.add_argument("--timeout", type=POSITIVE, default=30.0, help="s to find the vehicle")
    lab.set_defaults(run=_lab_params)

    campaign = commands.add_parser(
        "campaign",
        help="thousands of lockstep flights on Ray: campaign FILE | report OUT | scaling FILE",
        description="campaign FILE flies every flight of a campaign file not yet stored "
        "(Ctrl-C stops, the same command resumes); campaign report OUT writes its report; "
        "campaign scaling FILE times the same flights in a loop and on 1 and 2 Ray workers.",
    )
    campaign.add_argument("target", metavar="FILE|report|scaling")
    campaign.add_argument(
        "path",
        nargs="?",
        metavar="OUT|FILE",
        help="report: the campaign's output folder; scaling: its file",
    )
    campaign.add_argument("--out", metavar="DIR", help="output folder (default: campaigns/NAME)")
    campaign.add_argument(
        "--address",
        metavar="HOST:PORT",
        help="an existing Ray cluster (default: a local Ray on this machine)",
    )
    campaign.add_argument(
        "--workers", type=whole(1, 4096), metavar="N", help="local Ray's CPUs (default: every core)"
    )
    campaign.add_argument(
        "--flights",
        type=whole(2, 100_000),
        default=40,
        metavar="N",
        help="scaling: how many flights to time (default: 40)",
    )
    campaign.add_argument(
        "--markdown",
        metavar="FILE",
        help="report: write it here (default: OUT/report.md), plots beside",
    )
    campaign.set_defaults(run=_campaign)

    demo = commands.add_parser("demo", help="fly every controller on the design model")
    demo.add_argument(
        "--controllers",
        type=_controller_list,
        default=list(CONTROLLERS),
        help=f"comma-separated names (default: {everyone})",
    )
    demo.add_argument("--duration", type=POSITIVE, default=40.0, help="seconds (default: 40)")
    demo.set_defaults(run=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``groundctl`` console script."""
    args = build_parser().parse_args(argv)
    if args.command in ("fly", "console", "identify"):
        args.connect_given = args.connect is not None
        args.connect = args.connect or DEFAULT_CONNECT
        if args.mocap is None and args.position_source == "mocap":
            args.mocap = DEFAULT_MOCAP
    try:
        result: int = args.run(args)
    except ConfigError as exc:
        print(f"groundctl: {exc}", file=sys.stderr)
        return 2
    return result


if __name__ == "__main__":
    sys.exit(main())
