"""Fly a mission offboard (DESIGN 6): the live shell of the flight core.

:class:`groundctl.flight.core.FlightCore` decides everything; this module feeds it the
poses (in the pose's own callback when ticking on mocap, else at precise deadlines), the
vehicle's telemetry (each change, as MAVSDK reports it) and the answers to its commands,
and carries out what it returns: the setpoint to MAVSDK, the stream's release, the
commands as tasks, the events and rows into the flight's log folder.

On an exception while groundctl is in charge, the stream is released and the vehicle
asked to hold (PX4's own failsafe takes over if that does not arrive).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from groundctl.control import stability
from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.filters import VelocityFilter
from groundctl.control.poles import euler_step_bound
from groundctl.control.registry import controller_spec, make_controller
from groundctl.control.rotations import euler_from_quat
from groundctl.control.types import ConfigError, KnownModel
from groundctl.flight.core import (
    Actions,
    Command,
    FlightCore,
    FlightPlan,
    Outcome,
    Phase,
    TickRow,
    Trajectory,
)
from groundctl.flight.gates import GATE_NAMES, Gate, GateSettings
from groundctl.link.receipts import ReceiptListener
from groundctl.link.ulog import download_flight_log
from groundctl.link.vehicle import TELEMETRY_COLUMNS, CommandResult, TelemetrySnapshot, VehicleLink
from groundctl.logs.metrics import flight_metrics, tracking_metrics
from groundctl.logs.writer import CsvStream, FlightLog, read_ticks
from groundctl.mission.feasibility import check_feasibility
from groundctl.mission.schema import Mission, MissionError
from groundctl.mocap.source import MocapSource, PoseSample
from groundctl.runtime.timing import DeadlineTimer, PoseTicks
from labspec.frames import FrameConvention
from labspec.priority import FLIGHT_NICENESS, raised_priority

SKIPPABLE_GATES = tuple(name for name in GATE_NAMES if name != "reference")
MAX_CATCH_UP = 5
"""Missed ticks run back to back after a stall (the controllers' observers and
differentiators assume a fixed step); beyond this the schedule is re-phased."""
TICK_MODES = ("auto", "mocap", "fixed")
STEP_BOUNDS = (0.25, 2.5)
"""On mocap ticks, the step each observer takes is the measured pose interval bounded to
these multiples of the nominal one (a duplicate frame, a gap): the guard judges gaps by
the pose's age, the observers never integrate across one as if nothing happened."""
POSE_WAIT = 3.0
"""On mocap ticks, nominal intervals without a pose before the core looks anyway."""
ANSWER_WAIT = 5.0
"""s a finished flight waits for commands still unanswered before it lets them go."""
ERROR_HOLD = 0.5
"""s an exception mid-flight waits for its hold command before it goes on."""
GATE_WAIT = 30.0
"""s a failing gate may take to pass before refusing: a vehicle just switched on takes
10–20 s for EKF2 to take up the vision ("Preflight Fail: horizontal position unstable"
from PX4 SITL meanwhile)."""
GATE_HOLD = 1.0
"""s every gate must pass in a row: an EKF2 starting on a new vision stream reports
healthy, then a health failure, for a moment."""


def tick_mode(
    requested: str, position_source: str, onboard: bool, controller_rate: float, pose_rate: float
) -> tuple[str, str]:
    """``(mode, why)``: how the loop is driven, said in the flight's events. ``onboard``:
    the vehicle's own controller flies what is streamed, at the fixed rate."""
    if requested == "fixed":
        return "fixed", "asked for"
    if requested == "mocap":
        if onboard:
            raise ConfigError(
                "an onboard controller streams the reference: it ticks at a fixed rate"
            )
        if pose_rate <= 0:
            raise ConfigError("no pose rate measured yet to tick on: is the mocap streaming?")
        return "mocap", "asked for"
    if position_source != "mocap":
        return "fixed", "the pose comes from telemetry"
    if onboard:
        return "fixed", "the onboard controller streams the reference"
    if pose_rate <= 0:
        return "fixed", "no pose rate measured yet"
    if controller_rate > 1.05 * pose_rate:
        return "fixed", (
            f"the controller runs at {controller_rate:g} Hz, faster than the "
            f"{pose_rate:.0f} Hz pose stream"
        )
    return "mocap", f"a new pose at {pose_rate:.0f} Hz"


def loop_rate(mode: str, pose_rate: float, mission: Mission, controller_rate: float) -> float:
    """Hz the controller steps at: the pose rate on mocap ticks, else the mission's (or
    the controller's own) fixed rate."""
    return pose_rate if mode == "mocap" else (mission.rate_hz or controller_rate)


class FlightRefusedError(RuntimeError):
    """The flight was refused before it started (the message says why and what would do)."""


@dataclass
class FlightResult:
    outcome: Outcome
    folder: Path
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        """Flown to the end and landed by groundctl."""
        return self.outcome.kind == "completed" and not self.outcome.then

    @property
    def yielded(self) -> bool:
        """Someone else took the vehicle (and the guard had not stopped the flight)."""
        return self.outcome.kind == "yielded" or (
            self.outcome.kind == "completed" and bool(self.outcome.then)
        )

    @property
    def reason(self) -> str:
        return self.outcome.summary


@dataclass
class FlightControls:
    """What an operator can do to a flight in progress (CLI signal handler, console)."""

    abort: asyncio.Event = field(default_factory=asyncio.Event)
    """Hold, then land (after a yield: quit, sending nothing)."""
    kill: asyncio.Event = field(default_factory=asyncio.Event)
    """Force disarm now."""


Progress = Callable[[TickRow, float], None]
"""Called with every tick flown and the trajectory's duration, on the control loop: it
must return at once."""


class Script(Protocol):
    """What a scripted flight's reference offers the flight core."""

    def trajectory_from(self, start: tuple[float, float, float]) -> Trajectory: ...

    def tracking_window(self) -> tuple[float, float]: ...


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
    mission_file: str | None = None
    model_file: str | None = None
    """The files the check's refusal names in the ``groundctl tune`` command it gives."""
    tick: str = "auto"
    """``mocap``: one controller step per new pose, the moment it is decoded, every
    observer stepping by the measured interval; ``fixed``: the mission's rate on precise
    deadlines; ``auto``: ``mocap`` where mocap is the pose source and the controller's
    rate is not above the pose rate (:func:`tick_mode`)."""
    receipts_port: int | None = None
    """Loopback UDP port on which sim-bridge reports when each setpoint arrived
    (``--sim``): the setpoint → vehicle latency in ticks.csv."""
    on_phase: Callable[[Phase, Outcome], None] | None = None
    """Told of every phase the flight enters, with the outcome so far (the console's
    banner: the guard's reason, who took the vehicle)."""
    frame: FrameConvention | None = None
    """The mocap's frame convention (the gates search for a better one); None: no mocap."""
    forwarding: bool = False
    """The mocap is forwarded to the vehicle as vision (the vision gate judges PX4's fusion)."""
    skip_gates: frozenset[str] = frozenset()
    """Gates not to refuse on (``--skip-gate NAME``), each said in events.log."""
    gate_wait: float = GATE_WAIT
    """s a failing gate may take to pass before the flight is refused."""
    on_gates: Callable[[list[Gate]], None] | None = None
    """Told of the gates' judgement on each look before arming (the console's banner)."""
    ulog: bool = True
    """Download PX4's own log of the flight into its folder once disarmed (``--no-ulog``)."""
    script: Script | None = None
    """A script's growing reference (:mod:`groundctl.api`) in place of the mission's
    segments: flown from its takeoff, scored over its window, landed when it closes."""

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
        unknown = sorted(self.skip_gates - set(SKIPPABLE_GATES))
        if unknown:
            raise ConfigError(
                f"no gate {', '.join(unknown)}; the gates: {', '.join(SKIPPABLE_GATES)}"
            )
        if not (math.isfinite(self.gate_wait) and 0.0 <= self.gate_wait <= 600.0):
            raise ConfigError(f"gate wait must be 0..600 s, got {self.gate_wait!r}")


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
    and scored like the pose source: what the vehicle flew, not what it believed.
    :class:`FlightRefusedError` if the flight never started."""
    flight = LiveFlight(mission, link, source, model, log_root, options or FlightOptions(),
                        controls or FlightControls(), progress, witness)  # fmt: skip
    return await flight.run()


class LiveFlight:
    """One flight's shell: the core, the link, the pose source and the log folder."""

    def __init__(
        self,
        mission: Mission,
        link: VehicleLink,
        source: MocapSource,
        model: KnownModel,
        log_root: Path,
        opts: FlightOptions,
        controls: FlightControls,
        progress: Progress | None,
        witness: MocapSource | None,
    ) -> None:
        self.mission, self.link, self.source, self.model = mission, link, source, model
        self.opts, self.controls, self.progress, self.witness = opts, controls, progress, witness
        self.name = opts.controller or mission.controller
        self.spec = controller_spec(self.name)
        self.config = mission.config_for(self.name)
        self.stats = source.stats()
        self.mode, self.why = tick_mode(opts.tick, opts.position_source, self.spec.onboard,
                                        self.spec.rate_hz, self.stats.rate_hz)  # fmt: skip
        self.rate = loop_rate(self.mode, self.stats.rate_hz, mission, self.spec.rate_hz)
        self.controller = make_controller(self.name, model, 1.0 / self.rate, self.config)
        self.core = FlightCore(self._plan(), self.controller, time.perf_counter)
        self.log = FlightLog(log_root, f"{mission.name}-{self.name}")
        self.telemetry_csv = CsvStream(self.log.folder / "telemetry.csv", TELEMETRY_COLUMNS)
        self.witness_csv = (
            CsvStream(self.log.folder / "witness.csv", WITNESS_COLUMNS) if witness else None
        )
        self.rows = TickRows(self.log)
        self.receipts = None if opts.receipts_port is None else ReceiptListener(opts.receipts_port)
        self.timer = DeadlineTimer()
        self.tasks: set[asyncio.Future[Any]] = set()
        self.previous = (link.on_event, link.on_position, link.on_status)
        self.unsubscribe: Callable[[], None] = _nothing
        self.told_gates: list[Gate] = []
        self.predicted_rmse = math.nan
        """m: the loop model's tracking on this reference (NaN: not predicted)."""

    def _plan(self) -> FlightPlan:
        on_mocap = self.mode == "mocap"
        dt = 1.0 / self.rate
        bounds = (STEP_BOUNDS[0] * dt, STEP_BOUNDS[1] * dt)
        if on_mocap:
            bounds = (bounds[0], min(bounds[1], 0.9 * euler_step_bound(self.controller)))
        telemetry = self.opts.position_source == "telemetry"
        if self.opts.script is not None:
            script = self.opts.script
            return FlightPlan(
                script.trajectory_from, self.mission.guard, self.rate, self.model.hover_thrust,
                on_mocap=on_mocap, step_bounds=bounds, disarm_timeout=self.opts.disarm_timeout,
                window_of=script.tracking_window, gates=GateSettings(
                    self.opts.frame, not telemetry, self.opts.forwarding, self.opts.skip_gates,
                    self.opts.gate_wait, GATE_HOLD,
                ),
            )  # fmt: skip
        return FlightPlan.for_mission(
            self.mission, self.rate, self.model.hover_thrust, on_mocap=on_mocap,
            step_bounds=bounds, disarm_timeout=self.opts.disarm_timeout,
            disturbances=tuple(self.mission.disturbances) if self.opts.apply_disturbances else (),
            rate_window=self.mission.guard.telemetry_rate_window if telemetry else None,
            excitation=self.opts.excitation, gates=GateSettings(
                self.opts.frame, not telemetry, self.opts.forwarding, self.opts.skip_gates,
                self.opts.gate_wait, GATE_HOLD,
            ),
        )  # fmt: skip

    # -- the flight ----------------------------------------------------------------------
    async def run(self) -> FlightResult:
        try:
            self._open()
            with raised_priority(FLIGHT_NICENESS, self.tell):  # above the machine's other work
                return await self._fly()
        except BaseException as err:
            if not isinstance(err, FlightRefusedError):
                self.tell(f"ERROR: {type(err).__name__}: {err}")
            await self._let_go_after_error()
            raise
        finally:
            self._close()

    async def _fly(self) -> FlightResult:
        await self._before_arming()
        watchers = [
            asyncio.ensure_future(self._watch(self.controls.abort, self.core.abort)),
            asyncio.ensure_future(self._watch(self.controls.kill, self.core.kill)),
        ]
        try:
            await (self._on_mocap() if self.mode == "mocap" else self._on_deadlines())
        finally:
            for watcher in watchers:
                watcher.cancel()
        if self.core.outcome.kind == "refused":
            lines = self.core.outcome.reason.splitlines()
            raise FlightRefusedError(
                "refused before arming, nothing armed:\n  " + "\n  ".join(lines)
                if len(lines) > 1 or lines[0].startswith("gate ")
                else lines[0]
            )
        return await self._finish()

    def _open(self) -> None:
        """The log folder's fixed part, the link's hooks, the flight's first words."""
        mission, opts = self.mission, self.opts
        try:
            self.log.write_text("mission.toml", Path(mission.source).read_text(encoding="utf-8"))
        except OSError:
            self.log.event(f"mission file {mission.source} could not be copied")
        record = _config_record(mission, self.name, self.config, self.rate, opts)
        # events.log and telemetry.csv count from clock_origin (CLOCK_MONOTONIC s, the
        # clock of ticks.csv's times and of every process on the machine)
        record |= {"tick": self.mode, "clock_origin": self.log.started}
        self.log.write_text("config.json", json.dumps(record, indent=2))
        self.link.on_event, self.link.on_position = self.tell, self._on_telemetry
        self.link.on_status = self._on_status
        gains = "mission" if self.name in mission.controller_configs else "published"
        kind = "on every new pose" if self.mode == "mocap" else "fixed rate"
        self.tell(
            f"mission {mission.source}, controller {self.name} at {self.rate:g} Hz "
            f"({kind}: {self.why}) ({gains} gains), pose from {opts.position_source}"
        )
        if mission.disturbances and not opts.apply_disturbances:
            self.tell(f"{len(mission.disturbances)} scheduled disturbances not applied: not a sim")

    async def _before_arming(self) -> None:
        if self.receipts is not None:
            try:
                await self.receipts.start()
            except OSError as err:
                self.tell(
                    f"setpoint receipts: cannot listen on port {self.opts.receipts_port}: {err}"
                )
                self.receipts = None
            self.rows.receipts = self.receipts
        # The pose stream measured before the checks: they hold the interpreter for a
        # second or more, and the stream's rate read after them would be what they left.
        path = await steady_path(self.opts.position_source, self.source)
        said: list[str] = []  # told here, on the loop: the checks run on a thread
        try:
            await asyncio.to_thread(self._check_feasibility, path, said.append)
        finally:
            for text in said:
                self.tell(text)
        if self.opts.attitude_loop is not None and not self.spec.onboard:
            said = []
            try:
                await asyncio.to_thread(_check_margins, self.name, self.config, self.model,
                                        self.rate, self.opts, path, said.append)  # fmt: skip
            finally:
                for text in said:
                    self.tell(text)
        ticks = "a tick per new pose" if self.mode == "mocap" else f"{self.rate:g} Hz deadlines"
        receipts = "yes" if self.receipts is not None else "none"
        self.tell(f"loop: {ticks}; receipts from the vehicle: {receipts}")

    def _check_feasibility(
        self, path: stability.MeasurementPath, tell: Callable[[str], None]
    ) -> None:
        """The reference against the vehicle's limits, from where it stands, with the
        predicted tracking; refuse one over a limit unless forced (on a thread)."""
        if self.opts.script is not None:
            tell("feasibility: a script's segments are checked against the geofence as they come")
            return
        for seg in self.mission.segments:
            if seg["type"] == "trajectory":
                tell(f"trajectory {seg['curve'].describe()}")
        sample = self.source.latest()
        start = (0.0, 0.0, 0.0)
        if sample is not None and np.all(np.isfinite(sample.position)):
            start = (float(sample.position[0]), float(sample.position[1]), 0.0)
        try:
            found = check_feasibility(
                self.mission, self.model.hover_thrust, self.opts.attitude_loop, [self.name],
                start, path,
            )  # fmt: skip
        except MissionError:
            return  # the core refuses a reference outside the guard's box, naming it
        tell("feasibility (the reference against the vehicle's limits):")
        for line in found.describe():
            tell(line)
        if self.name in found.predictions:
            self.predicted_rmse = found.predictions[self.name].rmse
        if not found.refused:
            return
        if self.opts.force:
            tell("flying anyway (--force)")
            return
        raise FlightRefusedError(f"Refused before arming: {found.refusal()}; --force flies anyway")

    async def _on_mocap(self) -> None:
        """A tick in each new pose's own callback; without one for POSE_WAIT intervals,
        a tick on the newest (stale) pose, so the guard looks at its age."""
        ticks = PoseTicks(asyncio.get_running_loop(), self._on_pose)
        self.unsubscribe = self.source.on_pose(ticks)
        self.tick(time.monotonic(), self.source.latest())
        wait = POSE_WAIT / self.rate
        while not self.core.finished:
            if not await ticks.wait(wait):
                self.tick(time.monotonic(), self.source.latest())

    def _on_pose(self, sample: PoseSample) -> None:
        if not self.core.finished:
            self.tick(time.monotonic(), sample)

    async def _on_deadlines(self) -> None:
        """A tick per precise deadline, missed ones run back to back after a stall (up to
        MAX_CATCH_UP), then re-phased."""
        dt = 1.0 / self.rate
        deadline, caught_up = time.monotonic(), 0
        while not self.core.finished:
            now = time.monotonic()
            if now - deadline > 0.002:  # a stall: let the queued datagrams in before reading
                await asyncio.sleep(0)
                await asyncio.sleep(0)
                now = time.monotonic()
            self.tick(now, self.source.latest(), deadline)
            deadline += dt
            behind = time.monotonic() - deadline
            if behind > 0:
                caught_up += 1
                if caught_up > MAX_CATCH_UP:  # give up the missed ticks, keep the phase
                    deadline += math.ceil(behind / dt) * dt
                    caught_up = 0
                continue
            caught_up = 0
            await self.timer.sleep_until(deadline)

    def tick(self, now: float, sample: PoseSample | None, deadline: float | None = None) -> None:
        """The one tick: the core decides, the setpoint goes out, then the rest."""
        mocap = self.witness.latest() if self.witness is not None else None
        acts = self.core.tick(
            now, sample, self.stats.rate_hz, self.link.status(now), deadline, mocap
        )
        handoff = self.carry_out(acts)
        self.core.settle()
        if self.opts.on_gates is not None and self.core.gates is not self.told_gates:
            self.told_gates = self.core.gates
            self.opts.on_gates(self.core.gates)
        self.stats = self.source.stats()
        row = acts.row
        if row is None:
            return
        self._witness_row(row)
        self.rows.write(_tick_row(row, handoff, self.stats.rate_hz), row.setpoint)
        if self.progress is not None and row.setpoint is not None:
            assert self.core.trajectory is not None
            self.progress(row, self.core.trajectory.duration)

    def carry_out(self, acts: Actions) -> float:
        """The setpoint first (returns when it was handed to MAVSDK, NaN: none), then the
        release, the events and the commands."""
        handoff = math.nan
        if acts.setpoint is not None:
            handoff = time.monotonic()
            self.link.send(acts.setpoint)
        if acts.release:
            self.link.release_setpoints()
        for text in acts.events:
            self.tell(text)
            if "→" in text and self.opts.on_phase is not None:
                self.opts.on_phase(self.core.phase, self.core.outcome)
        for command in acts.commands:
            task = asyncio.ensure_future(self._command(command))
            self.tasks.add(task)
            task.add_done_callback(self.tasks.discard)
        return handoff

    async def _command(self, command: Command) -> None:
        result = await _send_command(self.link, command)
        self.carry_out(self.core.answered(command, result.ok, result.result, time.monotonic()))

    async def _watch(self, event: asyncio.Event, act: Callable[[float], Actions]) -> None:
        """The operator's abort or kill, each time it is set."""
        while True:
            await event.wait()
            event.clear()
            self.carry_out(act(time.monotonic()))

    def _on_status(self) -> None:
        """The vehicle's armed state, mode or land detector changed: logged, and is
        groundctl still in charge?"""
        now = time.monotonic()
        self._on_telemetry(self.link.snapshot())
        self.carry_out(self.core.observe(now, self.link.status(now)))

    def _on_telemetry(self, s: TelemetrySnapshot) -> None:
        """A row of telemetry.csv: on every position update and every change of state."""
        self.telemetry_csv.row(
            [s.received - self.log.started, s.flight_mode, int(s.armed), int(s.in_air),
             *map(float, s.position), *map(float, s.velocity), *map(float, s.attitude),
             s.battery_voltage]
        )  # fmt: skip

    def _witness_row(self, row: TickRow) -> None:
        if self.witness is None or self.witness_csv is None:
            return
        seen = self.witness.latest()
        if seen is not None and seen.valid:
            self.witness_csv.row([row.t, row.now - seen.received, *map(float, seen.position),
                                  *map(float, row.reference.position)])  # fmt: skip

    def tell(self, text: str) -> None:
        """Into the flight's events.log and on to whoever watches (CLI, console)."""
        self.log.event(text)
        self.previous[0](text)

    # -- the end ---------------------------------------------------------------------------
    async def _finish(self) -> FlightResult:
        self.rows.flush()
        await self._settle_commands()
        outcome = self.core.outcome
        metrics = _metrics(self.log, self.name, self.mission, self.rate, outcome,
                           self.core.window(), self.source)  # fmt: skip
        if self.witness_csv is not None:
            self.witness_csv.close()
            metrics |= _witness_metrics(self.log.folder / "witness.csv", self.core.window())
        metrics["observer_input"] = getattr(self.config, "observer_input", "none")
        metrics["predicted_rmse_m"] = self.predicted_rmse
        self.log.write_json("metrics.json", metrics)
        await self._px4_log()
        try:
            from groundctl.logs.plots import plot_flight

            # on a thread: drawn on the loop they held it, and the link's heartbeats, for
            # 1.4 s (6 s on a loaded machine: the console showed COMM LOST after a flight)
            title = f"{self.mission.name}: {self.name}"
            await asyncio.to_thread(plot_flight, self.log.folder, title, self.core.window())
        except Exception as err:  # plots are a convenience; the data is already safe
            self.tell(f"plots failed: {err!r}")
        return FlightResult(outcome, self.log.folder, metrics)

    async def _px4_log(self) -> None:
        """PX4's ULog of the flight, once the vehicle is disarmed (PX4 closes it then)."""
        if not self.opts.ulog:
            self.tell("PX4 log: not downloaded (--no-ulog)")
            return
        if self.link.snapshot().armed:
            self.tell("PX4 log: not downloaded, the vehicle is still armed (PX4 writes it)")
            return
        began = self.core.began if math.isfinite(self.core.began) else self.log.started
        await download_flight_log(self.link.system, self.log.folder, self.link.boot_clock,
                                  began, self.tell)  # fmt: skip

    async def _settle_commands(self) -> None:
        """Commands still unanswered get ANSWER_WAIT s more; their answers are logged."""
        if self.tasks:
            await asyncio.wait(set(self.tasks), timeout=ANSWER_WAIT)

    async def _let_go_after_error(self) -> None:
        """An exception while in charge: release the stream and ask the vehicle to hold."""
        in_charge = self.core.phase in (Phase.ARMING, Phase.OFFBOARD, Phase.MISSION)
        if not in_charge:
            return
        with contextlib.suppress(BaseException):  # the link may be gone: PX4's failsafe acts
            self.link.release_setpoints()
            await asyncio.wait_for(asyncio.shield(self.link.hold()), ERROR_HOLD)

    def _close(self) -> None:
        self.unsubscribe()
        self.timer.close()
        self.rows.flush()
        for task in list(self.tasks):
            task.cancel()
        if self.receipts is not None:
            self.receipts.close()
        self.link.on_event, self.link.on_position, self.link.on_status = self.previous
        self.telemetry_csv.close()
        if self.witness_csv is not None:
            self.witness_csv.close()
        self.log.close()


async def _send_command(link: VehicleLink, command: Command) -> CommandResult:
    """Carry out one of the core's commands on the link (each answer logged there)."""
    if command.kind == "params":
        results = [await link.set_param(name, value) for name, value in command.params]
        failed = next((r for r in results if not r.ok), None)
        return failed or CommandResult("disturbance", True, "SUCCESS")
    send = {"arm": link.arm, "offboard": link.start_offboard, "hold": link.hold,
            "land": link.land, "kill": link.kill}[command.kind]  # fmt: skip
    return await send()


def _nothing() -> None:
    return None


def _clock(value: float) -> str:
    """A CLOCK_MONOTONIC time for ticks.csv, to the microsecond."""
    return f"{value:.6f}" if math.isfinite(value) else "nan"


def _tick_row(row: TickRow, handoff: float, pose_rate: float) -> list[Any]:
    """One row of ticks.csv but its last value (the vehicle's receipt, :class:`TickRows`)."""
    nan3 = [math.nan] * 3
    sample, reference, out, sp = row.sample, row.reference, row.output, row.setpoint
    if out is None or sp is None:
        internals = nan3 * 3
        setpoint = [math.nan] * 4 + [0, 0]
    else:
        i = out.internals
        internals = [
            *map(float, i.f_hat),
            *map(float, i.accel_command),
            *map(float, i.velocity_ref),
        ]
        setpoint = [*sp.attitude_thrust(), int(sp.tilt_limited), int(sp.thrust_limited)]
    own_roll, own_pitch = (math.nan, math.nan)
    if row.own_attitude is not None:
        own_roll, own_pitch, _ = euler_from_quat(row.own_attitude)
    if sample is None:
        pose = [math.inf, float(pose_rate), 0, *nan3, *nan3, *nan3]
        latency, arrival, error = math.nan, math.nan, nan3
    else:
        roll, pitch, yaw = euler_from_quat(sample.attitude)
        pose = [row.now - sample.received, float(pose_rate), int(sample.valid),
                *sample.position.tolist(), *sample.velocity.tolist(), roll, pitch, yaw]  # fmt: skip
        latency = math.nan if sample.latency is None else sample.latency
        arrival, error = sample.received, list(map(float, sample.position - reference.position))
    return [row.t, *pose, *map(float, reference.position), *map(float, reference.velocity),
            *map(float, reference.acceleration), *error, *internals, *setpoint, row.late,
            row.step_us, int(row.tripped), own_roll, own_pitch, latency, float(row.step_dt),
            _clock(arrival), _clock(handoff)]  # fmt: skip


class TickRows:
    """Writes ticks.csv rows. With setpoint receipts (loopback sim-bridge) a row waits
    for its setpoint's receipt, which comes within a fraction of a millisecond, and is
    written with it; a row still waiting when the next one comes (or the flight ends) is
    written without (NaN), so at most one row is ever held back."""

    def __init__(self, log: FlightLog, receipts: ReceiptListener | None = None) -> None:
        self.log = log
        self.receipts = receipts
        self.pending: list[Any] | None = None

    def write(self, row: list[Any], sent: Any) -> None:
        self.flush()
        if self.receipts is None or sent is None or sent.kind != "attitude":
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


async def steady_path(
    position_source: str, source: MocapSource, settle: float = 0.5, tries: int = 6
) -> stability.MeasurementPath:
    """:func:`measurement_path` once the stream's rate holds within 10 % over ``settle``
    s (at most ``tries`` times): PX4 takes a moment to stream at a rate just asked for
    (LOCAL_POSITION_NED read at 30 Hz, its default, before the 100 Hz asked came)."""
    path = measurement_path(position_source, source)
    for _ in range(tries):
        await asyncio.sleep(settle)
        again = measurement_path(position_source, source)
        if abs(again.pose_rate_hz - path.pose_rate_hz) <= 0.1 * again.pose_rate_hz:
            return again
        path = again
    return path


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
    path: stability.MeasurementPath,
    tell: Callable[[str], None],
) -> None:
    """The stability check before arming: refuse (unless forced) with the margins and a
    gain set that meets them."""
    assert opts.attitude_loop is not None
    plant = stability.Plant(model, opts.attitude_loop, rate, path, VelocityFilter)
    report = stability.check(name, config, plant)
    tell(f"stability check: {report.describe()} (pose {path.pose_rate_hz:.2f} Hz, "
         f"{path.pose_latency * 1e3:.0f} ms late, velocity "
         f"{'differentiated' if path.differentiated else 'from the vehicle'})")  # fmt: skip
    if report.ok:
        return
    if opts.force:
        tell("flying anyway (--force)")
        return
    tune = f"groundctl tune {opts.mission_file or 'MISSION'} --model {opts.model_file or 'FILE'}"
    raise FlightRefusedError(
        f"Refused before arming: {name} misses the margins (the check above); --force flies "
        f"anyway.\n  Gains that meet them, ready to fly: {tune} --controllers {name} "
        "--write tuned.toml"
    )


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
    outcome: Outcome,
    window: tuple[float, float],
    source: MocapSource,
) -> dict[str, Any]:
    ticks = {k: np.asarray(v) for k, v in read_ticks(log.folder).items()}
    metrics = flight_metrics(ticks, window, 1.0 / rate)
    stats = source.stats()
    completed = outcome.kind == "completed" and not outcome.then
    metrics |= {
        "controller": name,
        "mission": mission.name,
        "completed": completed,
        "lost_control": outcome.kind == "lost",
        "yielded": outcome.kind == "yielded" or bool(outcome.then),
        "outcome": outcome.kind,
        "reason": f"{outcome.reason}; then {outcome.then}" if outcome.then else outcome.reason,
        "decided_at_s": outcome.at,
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
    metrics["success"] = bool(completed and all(checks))
    return metrics
