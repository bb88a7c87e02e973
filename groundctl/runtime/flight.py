"""Fly a mission offboard (DESIGN 6): newest pose → state → reference → controller →
attitude-thrust setpoint through MAVSDK, at a fixed deadline-scheduled rate, under a
guard that is independent of the mission.

On a guard event or the operator's abort the loop stops streaming (``offboard.stop()``:
PX4 holds), waits ``land_after_hold`` and lands; on any exception it stops offboard too,
so PX4's own failsafe can act (MAVSDK would otherwise keep re-sending the last setpoint
at 20 Hz for as long as the process lives).
"""

from __future__ import annotations

import asyncio
import copy
import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.control import stability
from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.baselines.px4_pid import px4_in_air
from groundctl.control.filters import VelocityFilter
from groundctl.control.outer import SplitStep
from groundctl.control.poles import euler_step_bound
from groundctl.control.registry import controller_spec, make_controller
from groundctl.control.rotations import euler_from_quat
from groundctl.control.types import (
    AttitudeThrustSetpoint,
    ConfigError,
    KnownModel,
    OuterLoopOutput,
    Reference,
    Vec,
    VehicleState,
)
from groundctl.link.receipts import ReceiptListener
from groundctl.link.vehicle import TELEMETRY_COLUMNS, TelemetrySnapshot, VehicleLink
from groundctl.logs.metrics import flight_metrics, tracking_metrics
from groundctl.logs.writer import CsvStream, FlightLog, read_ticks
from groundctl.mission.schema import Mission
from groundctl.mocap.source import MocapSource, MocapStats, PoseSample
from groundctl.runtime.guard import guard_reason
from groundctl.runtime.timing import DeadlineTimer, PoseWakeup, Rehearsal

ONBOARD = "px4-position"
"""Not a groundctl controller: the mission's reference streamed as position + velocity
setpoints for the autopilot's own position controller (PX4's mc_pos_control, what a
user would otherwise fly), scored like any flight."""

ARM_RETRY = 5.0
"""s to go on asking when the vehicle denies arming (every denial is logged with PX4's
reason): a health check that fails for a moment as EKF2 takes up the vision stream."""

MAX_CATCH_UP = 5
"""Missed ticks run back to back after a stall (the controllers' observers and
differentiators assume a fixed step); beyond this the schedule is re-phased."""


TICK_MODES = ("auto", "mocap", "fixed")
STEP_BOUNDS = (0.25, 2.5)
"""On mocap ticks, the step each observer takes is the measured pose interval bounded to
these multiples of the nominal one (a duplicate frame, a gap): the guard judges gaps by
the pose's age, the observers never integrate across one as if nothing happened."""
POSE_WAIT = 3.0
"""On mocap ticks, nominal intervals without a pose before the guard looks anyway."""


def tick_mode(
    requested: str, position_source: str, onboard: bool, controller_rate: float, pose_rate: float
) -> tuple[str, str]:
    """``(mode, why)``: how the loop is driven, said in the flight's events."""
    if requested == "fixed":
        return "fixed", "asked for"
    if requested == "mocap":
        if onboard:
            raise ConfigError(
                f"{ONBOARD} streams the mission's reference: it ticks at a fixed rate"
            )
        if pose_rate <= 0:
            raise ConfigError("no pose rate measured yet to tick on: is the mocap streaming?")
        return "mocap", "asked for"
    if position_source != "mocap":
        return "fixed", "the pose comes from telemetry"
    if onboard:
        return "fixed", f"{ONBOARD} streams the reference"
    if pose_rate <= 0:
        return "fixed", "no pose rate measured yet"
    if controller_rate > 1.05 * pose_rate:
        return "fixed", (
            f"the controller runs at {controller_rate:g} Hz, faster than the "
            f"{pose_rate:.0f} Hz pose stream"
        )
    return "mocap", f"a new pose at {pose_rate:.0f} Hz"


class FlightRefusedError(RuntimeError):
    """The flight was refused before arming (the message says why and what would do)."""


@dataclass
class FlightResult:
    completed: bool
    reason: str
    folder: Path
    metrics: dict[str, Any] = field(default_factory=dict)


@dataclass
class FlightControls:
    """What an operator can do to a flight in progress (CLI signal handler, console)."""

    abort: asyncio.Event = field(default_factory=asyncio.Event)
    """Hold, then land."""
    kill: asyncio.Event = field(default_factory=asyncio.Event)
    """Force disarm now."""


@dataclass(frozen=True)
class TickRecord:
    """What one control tick saw and did, for whoever watches the flight (the CLI's
    progress line, the console's plots and loop health)."""

    t: float
    """s of mission time (the tick's scheduled time)."""
    duration: float
    sample: PoseSample
    reference: Reference
    pose_rate: float
    output: Any
    """The controller's output (setpoint and internals, e.g. f̂)."""
    late: float
    """s the tick ran after its deadline."""
    dt: float


Progress = Callable[[TickRecord], None]
"""Called once per tick, on the control loop: it must return at once."""


@dataclass(frozen=True)
class FlightOptions:
    controller: str | None = None
    """Default: the mission's."""
    position_source: str = "mocap"
    """``mocap`` or ``telemetry`` (the vehicle's LOCAL_POSITION_NED)."""
    apply_disturbances: bool = False
    """Set the simulator's SIM_* parameters on the mission's schedule (``--sim``)."""
    disarm_timeout: float = 30.0
    """s to wait for the vehicle to land and disarm after the flight."""
    excitation: Callable[[float], tuple[float, float, float]] | None = None
    """Mission time → (roll rad, pitch rad, normalised thrust) added to every setpoint
    sent (``groundctl identify``); bounded by whoever makes it."""
    attitude_loop: AttitudeLoopModel | None = None
    """The vehicle's identified attitude loop: the controller is checked against it
    before arming (:mod:`groundctl.control.stability`)."""
    force: bool = False
    """Fly even if the stability check predicts too little margin."""
    tick: str = "auto"
    """``mocap``: one controller step per new pose, the moment it is decoded, every
    observer stepping by the measured interval; ``fixed``: the mission's rate on precise
    deadlines; ``auto``: ``mocap`` where mocap is the pose source and the controller's
    rate is not above the pose rate (:func:`tick_mode`)."""
    receipts_port: int | None = None
    """Loopback UDP port on which sim-bridge reports when each setpoint arrived
    (``--sim``): the setpoint → vehicle latency in ticks.csv."""
    rehearse: bool = True
    """Ticking on mocap, go over the next pose's path on copies just before it is due,
    so it runs from warm caches (:class:`groundctl.runtime.timing.Rehearsal`)."""

    def __post_init__(self) -> None:
        if self.position_source not in ("mocap", "telemetry"):
            raise ConfigError(
                f"position source must be mocap or telemetry, got {self.position_source!r}"
            )
        if self.tick not in TICK_MODES:
            raise ConfigError(f"tick must be one of {', '.join(TICK_MODES)}, got {self.tick!r}")
        if self.tick == "mocap" and self.position_source != "mocap":
            raise ConfigError("ticking on new poses needs mocap as the pose source")
        if not (math.isfinite(self.disarm_timeout) and self.disarm_timeout > 0):
            raise ConfigError(f"disarm_timeout must be > 0 s, got {self.disarm_timeout!r}")


def _config_record(
    mission: Mission, name: str, config: Any, rate: float, opts: FlightOptions
) -> dict[str, Any]:
    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return {k: plain(v) for k, v in dataclasses.asdict(value).items()}
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        if isinstance(value, np.ndarray):
            return value.tolist()
        return value

    return {
        "mission": mission.name,
        "mission_file": mission.source,
        "vehicle": mission.vehicle,
        "controller": name,
        "gains": plain(config),
        "gains_from": "mission" if name in mission.controller_configs else "published",
        "rate_hz": rate,
        "position_source": opts.position_source,
        "guard": plain(mission.guard),
        "disturbances": [dataclasses.asdict(d) for d in mission.disturbances]
        if opts.apply_disturbances
        else [],
        "success": mission.success,
    }


async def fly(
    mission: Mission,
    link: VehicleLink,
    source: MocapSource,
    model: KnownModel,
    log_root: Path,
    options: FlightOptions | None = None,
    controls: FlightControls | None = None,
    progress: Progress | None = None,
    witness: MocapSource | None = None,
) -> FlightResult:
    """Arm, fly ``mission`` offboard, land, disarm; write the log folder. A ``witness``
    (mocap beside ``--position-source telemetry``) is logged every tick in witness.csv
    and scored like the pose source: what the vehicle flew, not what it believed."""
    opts = options or FlightOptions()
    controls = controls or FlightControls()
    name = opts.controller or mission.controller
    onboard = name == ONBOARD
    config = None if onboard else mission.config_for(name)
    rate = mission.rate_hz or (100.0 if onboard else controller_spec(name).rate_hz)
    pose_rate = source.stats().rate_hz
    spec_rate = 100.0 if onboard else controller_spec(name).rate_hz
    mode, why = tick_mode(opts.tick, opts.position_source, onboard, spec_rate, pose_rate)
    on_mocap = mode == "mocap"
    if on_mocap:
        rate = pose_rate
    dt = 1.0 / rate
    controller = None if onboard else make_controller(name, model, dt, config)
    # a controller whose observer can advance after the setpoint is handed off
    split = controller if isinstance(controller, SplitStep) else None
    step_bounds = (STEP_BOUNDS[0] * dt, STEP_BOUNDS[1] * dt)
    if controller is not None:
        step_bounds = (step_bounds[0], min(step_bounds[1], 0.9 * euler_step_bound(controller)))
    guard = mission.guard
    rate_window = guard.telemetry_rate_window if opts.position_source == "telemetry" else None

    log = FlightLog(log_root, f"{mission.name}-{name}")
    try:
        log.write_text("mission.toml", Path(mission.source).read_text(encoding="utf-8"))
    except OSError:
        log.event(f"mission file {mission.source} could not be copied")
    log.write_text(
        "config.json",
        json.dumps(_config_record(mission, name, config, rate, opts) | {"tick": mode}, indent=2),
    )
    telemetry_csv = CsvStream(log.folder / "telemetry.csv", TELEMETRY_COLUMNS)
    witness_csv = CsvStream(log.folder / "witness.csv", WITNESS_COLUMNS) if witness else None

    def witness_row(t: float, now: float, reference: Reference) -> None:
        if witness is None or witness_csv is None:
            return
        seen = witness.latest()
        if seen is None or not seen.valid:
            return
        witness_csv.row([t, now - seen.received, *map(float, seen.position),
                         *map(float, reference.position)])  # fmt: skip

    def on_telemetry(s: TelemetrySnapshot) -> None:
        telemetry_csv.row(
            [s.position_time - log.started, s.flight_mode, int(s.armed), int(s.in_air),
             *map(float, s.position), *map(float, s.velocity), *map(float, s.attitude),
             s.battery_voltage]
        )  # fmt: skip

    previous_event, previous_position = link.on_event, link.on_position

    def tell(text: str) -> None:
        """Into the flight's events.log and on to whoever watches (CLI, console)."""
        log.event(text)
        previous_event(text)

    link.on_event = tell
    link.on_position = on_telemetry
    tell(
        f"mission {mission.source}, controller {name} at {rate:g} Hz "
        f"({'on every new pose' if on_mocap else 'fixed rate'}: {why}) "
        f"({'mission' if name in mission.controller_configs else 'published'} gains), "
        f"pose from {opts.position_source}"
    )
    if mission.disturbances and not opts.apply_disturbances:
        tell(f"{len(mission.disturbances)} scheduled disturbances not applied: not a sim")
    streaming = False
    unanswered: list[asyncio.Future[Any]] = []
    reason: str | None = None
    window = mission.tracking_window()
    timer = DeadlineTimer()
    receipts = None if opts.receipts_port is None else ReceiptListener(opts.receipts_port)
    rows = TickRows(log)
    unsubscribe: Callable[[], None] = _nothing
    rehearsal: Rehearsal | None = None
    try:
        if receipts is not None:
            try:
                await receipts.start()
            except OSError as err:
                tell(f"setpoint receipts: cannot listen on port {opts.receipts_port}: {err}")
                receipts = None
            rows.receipts = receipts
        if opts.attitude_loop is not None and not onboard:  # before arming
            await asyncio.to_thread(_check_margins, name, config, model, rate, opts, source, tell)
        sample = source.latest()
        if sample is None or not sample.valid:
            raise RuntimeError(f"no valid pose from {source.body}: is the stream running?")
        start = (float(sample.position[0]), float(sample.position[1]), 0.0)
        mission.check_reference(start)  # before arming
        trajectory = mission.trajectory(start)
        if controller is None:  # the autopilot holds where it is until the reference moves
            first = trajectory.at(0.0)
            link.send_position_velocity(first.position, first.velocity, first.yaw)
        else:
            controller.reset(VehicleState(sample.position, sample.velocity, sample.attitude),
                             trajectory.at(0.0))  # fmt: skip
            link.send_attitude(0.0, 0.0, float(euler_from_quat(sample.attitude)[2]), 0.0)
        armed = await link.arm()
        retry_until = time.monotonic() + ARM_RETRY
        while armed.result == "COMMAND_DENIED" and time.monotonic() < retry_until:
            await asyncio.sleep(0.5)  # a health check settling: PX4 says which in STATUSTEXT
            armed = await link.arm()
        if not armed.ok:
            raise RuntimeError(f"the vehicle refused to arm: {armed.result} ({armed.detail})")
        started = await link.start_offboard()
        if not started.ok:
            raise RuntimeError(f"the vehicle refused OFFBOARD: {started.result}")
        streaming = True
        schedule = list(mission.disturbances) if opts.apply_disturbances else []
        changes: list[asyncio.Future[None]] = []
        began = time.monotonic()
        deadline = began
        caught_up = 0
        previous_stamp: float | None = None
        stepped_on: PoseSample | None = None
        stats = source.stats()
        handed_off: _HandedOff | None = None
        failure: Exception | None = None

        def tripped(sample: PoseSample | None, now: float, t: float, late: float) -> str | None:
            """The guard's verdict on this tick (lateness counts after the first second)."""
            return guard_reason(guard, sample, now, late if t > 1.0 else 0.0, stats.rate_hz,
                                link.link_age(now), rate_window)  # fmt: skip

        def pose_step(sample: PoseSample) -> float:
            """The controller's step on a new pose: its interval on the source's clock
            (bounded); once per pose."""
            nonlocal previous_stamp, stepped_on
            stepped_on = sample
            stamp = sample.source_time if sample.source_time is not None else sample.received
            step = dt
            if previous_stamp is not None:
                step = min(max(stamp - previous_stamp, step_bounds[0]), step_bounds[1])
            previous_stamp = stamp
            return step

        def hand_off(t: float, now: float, late: float, sample: PoseSample,
                     reference: Reference, step: float) -> _HandedOff:  # fmt: skip
            """The controller's setpoint for ``sample``, handed to MAVSDK."""
            assert controller is not None
            if hasattr(controller, "in_air"):  # PX4-PID's hover-thrust estimator gate
                controller.in_air = px4_in_air(t, sample.position)
            own = link.regulated_attitude(now)
            state = VehicleState(sample.position, sample.velocity, sample.attitude, own)
            tick = time.perf_counter_ns()
            out = (
                split.command(step, state, reference)
                if split is not None
                else controller.step(step, state, reference)
            )
            step_ns = time.perf_counter_ns() - tick
            sp = out.setpoint
            if opts.excitation is not None:
                d_roll, d_pitch, d_thrust = opts.excitation(t)
                thrust = min(max(sp.thrust + d_thrust, 0.0), 1.0)
                sp = dataclasses.replace(
                    sp, roll=sp.roll + d_roll, pitch=sp.pitch + d_pitch, thrust=thrust
                )
            handoff = time.monotonic()
            link.send_attitude(sp.roll, sp.pitch, sp.yaw, sp.thrust)
            return _HandedOff(t, now, late, sample, reference, step, own, out, sp, step_ns,
                              handoff)  # fmt: skip

        def after_hand_off(done: _HandedOff) -> MocapStats:
            """The rest of a tick, off the pose → setpoint path: the controller's settle,
            the log row, the progress line; the pose statistics the next tick's guard uses."""
            if split is not None:
                tick = time.perf_counter_ns()
                split.settle()
                done.step_ns += time.perf_counter_ns() - tick
            now_stats = source.stats()
            witness_row(done.t, done.now, done.reference)
            rows.write(_tick_row(done.t, done.now, done.sample, now_stats.rate_hz, done.reference,
                                 done.out, done.late, done.step_ns / 1e3, 0, done.sp, done.own,
                                 done.step, done.handoff), done.sp)  # fmt: skip
            if progress is not None:
                progress(TickRecord(done.t, trajectory.duration, done.sample, done.reference,
                                    now_stats.rate_hz, done.out, done.late, done.step))  # fmt: skip
            return now_stats

        def on_new_pose(sample: PoseSample) -> None:
            """A tick on mocap, up to the hand-off, in the pose's own callback (no wait for
            the flight task to wake): only an ordinary tick; a pose that ends the flight,
            trips the guard or brings a disturbance is left to the task's full tick."""
            nonlocal handed_off, failure
            if rehearsal is not None:
                rehearsal.cancel()
            if handed_off is not None or failure is not None or sample is stepped_on:
                return
            try:
                now = time.monotonic()
                t = max(0.0, sample.received - began)
                late = now - sample.received
                ordinary = not (
                    t > trajectory.duration
                    or controls.kill.is_set()
                    or controls.abort.is_set()
                    or (schedule and schedule[0].at <= t)
                )
                if not ordinary or tripped(sample, now, t, late):
                    return
                reference = trajectory.at(t)
                handed_off = hand_off(t, now, late, sample, reference, pose_step(sample))
            except Exception as err:  # raised in the flight task, as if it had ticked
                failure = err

        # what rehearses (its outputs go nowhere); a copy: the real one's state is untouched
        understudy = copy.deepcopy(controller) if on_mocap and opts.rehearse else None
        rehearsed: _HandedOff | None = None

        def rehearse() -> None:
            """The next pose's path, on the last tick's pose: the source's decode and
            frame map, the guard, the reference and the controller, all on copies."""
            assert rehearsed is not None
            source.rehearse()
            now, done = time.monotonic(), rehearsed
            tripped(done.sample, now, done.t, 0.0)
            reference = trajectory.at(min(done.t + done.step, trajectory.duration))
            state = VehicleState(done.sample.position, done.sample.velocity,
                                 done.sample.attitude, link.regulated_attitude(now))  # fmt: skip
            if isinstance(understudy, SplitStep):
                understudy.command(done.step, state, reference)
                understudy.settle()
            elif understudy is not None:
                understudy.step(done.step, state, reference)

        def after_mocap_tick(done: _HandedOff) -> MocapStats:
            """After a tick on mocap: the rest of it, then the next pose's rehearsal."""
            nonlocal rehearsed
            now_stats = after_hand_off(done)
            if rehearsal is not None and now_stats.rate_hz > 0:
                rehearsed = done
                rehearsal.after_pose(done.sample.received, 1.0 / now_stats.rate_hz)
            return now_stats

        if on_mocap:
            wakeup = PoseWakeup(
                asyncio.get_running_loop(), on_pose=None if controller is None else on_new_pose
            )
            unsubscribe = source.on_pose(wakeup)
            if controller is not None and opts.rehearse:
                rehearsal = Rehearsal(asyncio.get_running_loop(), rehearse,
                                      lambda err: tell(f"rehearsals stopped: {err!r}"))  # fmt: skip
        tell(f"loop: {'a tick per new pose' if on_mocap else f'{rate:g} Hz deadlines'}; "
             f"receipts from the vehicle: {'yes' if receipts is not None else 'none'}")  # fmt: skip
        while True:
            step = dt
            fresh = True
            if on_mocap:
                fresh = await wakeup.wait(POSE_WAIT * dt)
                if failure is not None:
                    raise failure
                now = time.monotonic()
                sample = source.latest()
                if handed_off is not None:  # ticked in the pose's callback: log it
                    done, handed_off = handed_off, None
                    stats = after_mocap_tick(done)
                    continue
                # a pose that came while the last tick ran leaves the wake-up set, and
                # the last tick may already have stepped on it: once per pose
                if fresh and sample is not None and sample is not stepped_on:
                    t = max(0.0, sample.received - began)  # the pose's own arrival
                    late = now - sample.received  # how long it waited for us
                    step = pose_step(sample)
                else:  # no new pose for POSE_WAIT intervals: the guard looks at its age
                    fresh, t, late = False, now - began, 0.0
            else:
                now = time.monotonic()
                late = max(0.0, now - deadline)
                if late > 0.002:  # a stall: let the queued mocap datagrams in before reading
                    await asyncio.sleep(0)
                    await asyncio.sleep(0)
                    now = time.monotonic()
                t = deadline - began  # the tick's scheduled time: fixed steps for the controller
                sample = source.latest()
            if t > trajectory.duration:
                break
            if controls.kill.is_set() or controls.abort.is_set():
                reason = "operator kill" if controls.kill.is_set() else "operator abort"
                break
            while schedule and schedule[0].at <= t:
                change = schedule.pop(0)
                tell(f"disturbance at {change.at:g} s: {change.summary}")
                changes.append(asyncio.ensure_future(_set_params(link, change.params)))
            reason = tripped(sample, now, t, late)  # on the last tick's pose rate: off the path
            reference: Reference = trajectory.at(t)
            if reason is not None:
                witness_row(t, now, reference)
                if sample is not None:
                    rows.write(_tick_row(t, now, sample, stats.rate_hz, reference, None, late,
                                         0.0, 1, None, None, step, math.nan), None)  # fmt: skip
                break
            if not fresh:
                stats = source.stats()
                continue  # nothing new to step on; the guard has looked
            assert sample is not None
            if controller is None:
                handoff = time.monotonic()
                link.send_position_velocity(reference.position, reference.velocity, reference.yaw)
                stats = source.stats()
                witness_row(t, now, reference)
                own = link.regulated_attitude(now)
                rows.write(_tick_row(t, now, sample, stats.rate_hz, reference, None, late, 0.0, 0,
                                     None, own, step, handoff), None)  # fmt: skip
                if progress is not None:
                    progress(TickRecord(t, trajectory.duration, sample, reference, stats.rate_hz,
                                        None, late, step))  # fmt: skip
                deadline += dt
                await timer.sleep_until(deadline)
                continue
            if on_mocap:
                stats = after_mocap_tick(hand_off(t, now, late, sample, reference, step))
                continue
            stats = after_hand_off(hand_off(t, now, late, sample, reference, step))
            deadline += dt
            behind = time.monotonic() - deadline
            if behind > 0:
                caught_up += 1
                if caught_up > MAX_CATCH_UP:  # give up the missed ticks, keep the phase
                    deadline += math.ceil(behind / dt) * dt
                    caught_up = 0
                continue
            caught_up = 0
            await timer.sleep_until(deadline)
        rows.flush()
        await asyncio.gather(*changes)
        if reason == "operator kill":
            tell("KILL: force disarm")
            streaming = False
            await link.kill()
        elif reason is None:
            tell("trajectory complete: landing")
            await link.stop_offboard()
            streaming = False
            await link.land()
        else:
            who = "ABORT" if reason == "operator abort" else "GUARD"
            tell(f"{who}: {reason}: hold, then land in {guard.land_after_hold:g} s")
            await _bounded(link.stop_offboard(), "offboard stop", tell, unanswered)
            streaming = False
            try:
                await asyncio.wait_for(controls.kill.wait(), guard.land_after_hold)
            except TimeoutError:
                await _bounded(link.land(), "land", tell, unanswered)
            else:
                tell("KILL: force disarm")
                await link.kill()
        if not await _wait_disarmed(link, controls, opts.disarm_timeout, reason is not None):
            tell(f"still armed {opts.disarm_timeout:g} s after the flight")
        else:
            tell("landed and disarmed")
        metrics = _metrics(log, name, mission, rate, reason, window, source)
        if witness_csv is not None:
            witness_csv.close()
            metrics |= _witness_metrics(log.folder / "witness.csv", window)
        metrics["observer_input"] = getattr(config, "observer_input", "none")
        metrics["rehearsals"] = 0 if rehearsal is None else rehearsal.count
        log.write_json("metrics.json", metrics)
        try:
            from groundctl.logs.plots import plot_flight

            plot_flight(log.folder, f"{mission.name}: {name}", window)
        except Exception as err:  # plots are a convenience; the data is already safe
            tell(f"plots failed: {err!r}")
        await asyncio.gather(*unanswered, return_exceptions=True)
        return FlightResult(reason is None, reason or "completed", log.folder, metrics)
    except BaseException as err:
        tell(f"ERROR: {type(err).__name__}: {err}")
        raise
    finally:
        if streaming:  # an exception mid-offboard: let PX4's failsafe take over
            try:
                await asyncio.shield(link.stop_offboard())
            except BaseException:  # the link may be gone; nothing else to do
                tell("offboard stop failed after an error")
        unsubscribe()
        if rehearsal is not None:
            rehearsal.cancel()
        timer.close()
        rows.flush()
        if receipts is not None:
            receipts.close()
        link.on_event, link.on_position = previous_event, previous_position
        telemetry_csv.close()
        if witness_csv is not None:
            witness_csv.close()
        log.close()


def _nothing() -> None:
    return None


def _clock(value: float) -> str:
    """A CLOCK_MONOTONIC time for ticks.csv, to the microsecond."""
    return f"{value:.6f}" if math.isfinite(value) else "nan"


def _tick_row(
    t: float,
    now: float,
    sample: PoseSample,
    pose_rate: float,
    reference: Reference,
    out: Any,
    late: float,
    step_us: float,
    tripped: int,
    sent: AttitudeThrustSetpoint | None,
    own_attitude: Vec | None,
    step_dt: float,
    handoff: float,
) -> list[Any]:
    """One row of ticks.csv but its last value (the vehicle's receipt, :class:`TickRows`);
    ``sent`` is the setpoint that went out (the controller's, plus any excitation)."""
    nan3 = [math.nan] * 3
    if out is None or sent is None:
        internals = nan3 * 3
        setpoint = [math.nan] * 4 + [0, 0]
    else:
        i, sp = out.internals, sent
        internals = [
            *map(float, i.f_hat),
            *map(float, i.accel_command),
            *map(float, i.velocity_ref),
        ]
        setpoint = [
            sp.roll,
            sp.pitch,
            sp.yaw,
            sp.thrust,
            int(sp.tilt_limited),
            int(sp.thrust_limited),
        ]
    roll, pitch, yaw = euler_from_quat(sample.attitude)
    own_roll, own_pitch = (math.nan, math.nan)
    if own_attitude is not None:
        own_roll, own_pitch, _ = euler_from_quat(own_attitude)
    latency = math.nan if sample.latency is None else sample.latency
    error = sample.position - reference.position
    return [t, now - sample.received, float(pose_rate), int(sample.valid),
            *map(float, sample.position), *map(float, sample.velocity), roll, pitch, yaw,
            *map(float, reference.position), *map(float, reference.velocity),
            *map(float, reference.acceleration), *map(float, error),
            *internals, *setpoint, late, step_us, tripped, own_roll, own_pitch, latency,
            float(step_dt), _clock(sample.received), _clock(handoff)]  # fmt: skip


@dataclass
class _HandedOff:
    """A tick up to its setpoint's hand-off; the rest (settle, log, progress) follows."""

    t: float
    now: float
    late: float
    sample: PoseSample
    reference: Reference
    step: float
    own: Vec | None
    out: OuterLoopOutput
    sp: AttitudeThrustSetpoint
    step_ns: int
    handoff: float


class TickRows:
    """Writes ticks.csv rows. With setpoint receipts (loopback sim-bridge) a row waits
    for its setpoint's receipt, which comes within a fraction of a millisecond, and is
    written with it; a row still waiting when the next one comes (or the flight ends) is
    written without (NaN), so at most one row is ever held back."""

    def __init__(self, log: FlightLog, receipts: ReceiptListener | None = None) -> None:
        self.log = log
        self.receipts = receipts
        self.pending: list[Any] | None = None

    def write(self, row: list[Any], sent: AttitudeThrustSetpoint | None) -> None:
        self.flush()
        if self.receipts is None or sent is None:
            self.log.tick([*row, "nan"])
            return
        self.pending = row
        self.receipts.expect(sent.roll, sent.pitch, sent.yaw, sent.thrust, self._received)

    def _received(self, received: float) -> None:
        if self.pending is not None:
            row, self.pending = self.pending, None
            self.log.tick([*row, _clock(received)])

    def flush(self) -> None:
        if self.pending is not None:
            row, self.pending = self.pending, None
            if self.receipts is not None:
                self.receipts.forget()
            self.log.tick([*row, "nan"])


def measurement_path(position_source: str, source: MocapSource) -> stability.MeasurementPath:
    """How the pose reaches the loop, at its measured rate: mocap with its reported
    latency (5 ms if it says none), or the vehicle's LOCAL_POSITION_NED with velocity."""
    rate = source.stats().rate_hz
    if position_source == "telemetry":
        default = stability.TELEMETRY_PATH
        return dataclasses.replace(default, pose_rate_hz=rate or default.pose_rate_hz)
    sample = source.latest()
    rate = rate or 120.0
    latency = sample.latency if sample is not None and sample.latency is not None else 0.005
    return stability.MeasurementPath(rate, latency)


def _check_margins(
    name: str,
    config: Any,
    model: KnownModel,
    rate: float,
    opts: FlightOptions,
    source: MocapSource,
    tell: Callable[[str], None],
) -> None:
    """The stability check before arming: refuse (unless forced) with the margins and a
    gain set that meets them."""
    assert opts.attitude_loop is not None
    path = measurement_path(opts.position_source, source)
    plant = stability.Plant(model, opts.attitude_loop, rate, path, VelocityFilter)
    report = stability.check(name, config, plant)
    tell(f"stability check: {report.describe()} (pose {path.pose_rate_hz:.2f} Hz, "
         f"{path.pose_latency * 1e3:.0f} ms late, velocity "
         f"{'differentiated' if path.differentiated else 'from the vehicle'})")  # fmt: skip
    if report.ok:
        return
    advice = stability.advice(name, config, plant)
    if opts.force:
        tell(f"flying anyway (--force); {advice}")
        return
    raise FlightRefusedError(
        f"{report.describe()}. Refused before arming; {advice}. --force flies anyway."
    )


async def _set_params(link: VehicleLink, params: tuple[tuple[str, float], ...]) -> None:
    for name, value in params:  # in order: a payload's cable length before its mass
        await link.set_param(name, value)


COMMAND_BUDGET = 0.5
"""s the guard's reaction waits for one command's answer: on a live link PX4 answers in
milliseconds; a silent vehicle cannot, and MAVSDK would retry for seconds. The command
goes on in the background (its result is logged when it comes) and so does the reaction."""

LAND_RETRY = 2.0
"""s between land commands while a stopped flight's vehicle is armed, heard and not
landing (the first one may have gone into a silent link)."""


async def _bounded(
    command: Any, action: str, tell: Callable[[str], None], unanswered: list[asyncio.Future[Any]]
) -> None:
    """Send ``command`` (a coroutine) and wait COMMAND_BUDGET for it at most."""
    task = asyncio.ensure_future(command)
    done, _ = await asyncio.wait({task}, timeout=COMMAND_BUDGET)
    if not done:
        tell(f"{action}: no answer within {COMMAND_BUDGET:g} s, going on without it")
        unanswered.append(task)


async def _wait_disarmed(
    link: VehicleLink, controls: FlightControls, timeout: float, stopped: bool = False
) -> bool:
    """Wait for the vehicle to disarm; after a guard stop or an abort (``stopped``), ask
    again to land every LAND_RETRY s while it is heard, armed and not landing."""
    deadline = time.monotonic() + timeout
    next_land = time.monotonic() + LAND_RETRY
    while time.monotonic() < deadline:
        snapshot = link.snapshot()
        if not snapshot.armed:
            return True
        if controls.kill.is_set():
            await link.kill()
            controls.kill.clear()
        now = time.monotonic()
        if stopped and now >= next_land:
            next_land = now + LAND_RETRY
            if link.link_age(now) < 0.5 and snapshot.flight_mode not in ("LAND", "KILL"):
                await link.land()
        await asyncio.sleep(0.05)
    return False


WITNESS_COLUMNS = ["t", "age", "x", "y", "z", "ref_x", "ref_y", "ref_z"]
"""witness.csv: per tick, the mocap pose beside a telemetry pose source (s of mission
time, s since it arrived, NED m) and the reference at that tick."""


def _witness_metrics(path: Path, window: tuple[float, float]) -> dict[str, Any]:
    """The witness's tracking figures as ``witness_rmse_m``, ``witness_mae_m`` and
    ``witness_max_err_m``: the vehicle's tracking as mocap saw it."""
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if len(rows) == 0:
        rows = np.zeros((0, len(WITNESS_COLUMNS)))
    figures = tracking_metrics(rows[:, 0], rows[:, 2:5], rows[:, 5:8], window)
    return {f"witness_{key}": figures[key] for key in ("rmse_m", "mae_m", "max_err_m")}


def _metrics(
    log: FlightLog,
    name: str,
    mission: Mission,
    rate: float,
    reason: str | None,
    window: tuple[float, float],
    source: MocapSource,
) -> dict[str, Any]:
    ticks = {k: np.asarray(v) for k, v in read_ticks(log.folder).items()}
    metrics = flight_metrics(ticks, window, 1.0 / rate)
    stats = source.stats()
    metrics |= {
        "controller": name,
        "mission": mission.name,
        "completed": reason is None,
        "lost_control": reason is not None and reason != "operator abort",
        "reason": reason or "completed",
        "loop_rate_hz": rate,
        "mocap_received": stats.received,
        "mocap_dropouts": stats.dropouts,
        "mocap_lost": stats.lost,
        "mocap_malformed": stats.malformed,
    }
    limits = mission.success
    checks = []
    if "max_rmse_m" in limits:
        checks.append(metrics["rmse_m"] <= limits["max_rmse_m"])
    if "max_error_m" in limits:
        checks.append(max(metrics["max_err_m"]) <= limits["max_error_m"])
    metrics["success"] = bool(reason is None and all(checks))
    return metrics
