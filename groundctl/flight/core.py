"""The flight core (DESIGN 6.1): one state machine decides every flight — live, in the
console, in ``groundctl identify`` and in the lockstep simulator — and the shells around
it only feed it and carry out what it returns. No I/O, no asyncio, no wall clock: every
call is given ``now``. The gates before arming are :mod:`groundctl.flight.gates`.

    PREFLIGHT (gates) → ARMING → OFFBOARD → MISSION → HOLD | FAILSAFE → LANDING → LANDED
                 └──────────── any state ────────────→ YIELDED  (someone else is in charge)

A flight is: :meth:`FlightCore.tick` on every new pose (or fixed deadline), whose
:class:`Actions` carry the setpoint to hand off, then :meth:`FlightCore.settle` (the
controller's step finishes off the pose → setpoint path); :meth:`FlightCore.observe` on
every telemetry change; :meth:`FlightCore.answered` when a command is answered;
:meth:`FlightCore.abort` and :meth:`FlightCore.kill` from the operator. Every transition
is an event with its cause.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

from groundctl.control.outer import OuterLoopController
from groundctl.control.rotations import euler_from_quat
from groundctl.control.types import (
    OuterLoopOutput,
    Reference,
    Setpoint,
    Vec,
    VehicleState,
)
from groundctl.flight.authority import Authority
from groundctl.flight.gates import Disagreement, Gate, GateSettings, GateView, VehicleHealth, judge
from groundctl.flight.guard import guard_reason
from groundctl.mission.schema import Disturbance, GuardLimits, Mission, MissionError
from groundctl.mocap.source import PoseSample

ARM_RETRY = 5.0
"""s to go on asking when the vehicle denies arming (every denial is logged with PX4's
reason): a health check that fails for a moment as EKF2 takes up the vision stream."""
ARM_RETRY_EVERY = 0.5
LAND_RETRY = 2.0
"""s between land commands while a stopped flight's vehicle is armed, heard and not
landing (the first one may have gone into a silent link)."""
HEARD = 0.5
"""s since the last telemetry within which the vehicle counts as heard."""
MODE_OF = {"offboard": "OFFBOARD", "hold": "HOLD", "land": "LAND"}
"""The mode each mode command asks for, as MAVSDK names PX4's modes."""


class Phase(StrEnum):
    PREFLIGHT = "preflight"
    ARMING = "arming"
    OFFBOARD = "offboard"
    MISSION = "mission"
    HOLD = "hold"
    """The operator's abort: the vehicle holds, then lands."""
    FAILSAFE = "failsafe"
    """The guard tripped: the vehicle holds, then lands."""
    LANDING = "landing"
    LANDED = "landed"
    YIELDED = "yielded"
    """Someone else is in charge: groundctl sends nothing but the operator's kill."""
    REFUSED = "refused"
    """The flight never started: a gate, the arming or OFFBOARD was refused."""


class Trajectory(Protocol):
    duration: float

    def at(self, t: float) -> Reference: ...


@dataclass(frozen=True)
class VehicleStatus:
    """What the vehicle says of itself, as the core needs it."""

    armed: bool
    mode: str
    """PX4's flight mode as MAVSDK names it (``OFFBOARD``, ``HOLD``, ``LAND``, …)."""
    in_air: bool
    """PX4's land detector."""
    link_age: float
    """s since any telemetry."""
    attitude: Vec | None = None
    """The autopilot's own attitude estimate, when fresh (the realised observer input)."""
    estimate: Vec | None = None
    """The autopilot's own local position (NED), when fresh and valid."""
    health: VehicleHealth | None = None


@dataclass(frozen=True)
class Command:
    """Something for the vehicle to do; the shell answers it with :meth:`FlightCore.answered`."""

    kind: str
    """``arm``, ``offboard``, ``hold``, ``land``, ``kill`` or ``params``."""
    serial: int
    params: tuple[tuple[str, float], ...] = ()
    """For ``params``: SIM_* values to set, in order (a disturbance of the schedule)."""


@dataclass(slots=True)
class TickRow:
    """One mission tick, for the log and whoever watches the flight."""

    t: float
    """s of mission time."""
    now: float
    sample: PoseSample | None
    pose_rate: float
    reference: Reference
    output: OuterLoopOutput | None
    setpoint: Setpoint | None
    """What was sent (the controller's, plus any excitation); None on a guard's trip."""
    late: float
    """s the tick ran after its pose arrived or its deadline."""
    step_dt: float
    tripped: bool
    own_attitude: Vec | None
    step_us: float = math.nan
    """The controller's command and settle, µs (NaN without a clock)."""


@dataclass(slots=True)
class Actions:
    """What the shell carries out, in this order: the setpoint, the release, the commands."""

    setpoint: Setpoint | None = None
    release: bool = False
    """Stop the setpoint stream now (MAVSDK's re-sending too), sending nothing."""
    commands: list[Command] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    row: TickRow | None = None


@dataclass(frozen=True)
class Outcome:
    """How a flight ended."""

    kind: str
    """``completed``, ``aborted``, ``lost`` (the guard), ``killed``, ``yielded``,
    ``refused``, or ``unfinished``."""
    reason: str
    at: float = math.nan
    """s of mission time it was decided."""
    then: str = ""
    """What followed that groundctl did not do (``HOLD by another source at t = …``)."""

    @property
    def summary(self) -> str:
        """The table's result: ``completed``, ``LOST: …``, ``YIELDED: …``."""
        head = {"completed": "completed", "lost": "LOST", "yielded": "YIELDED",
                "refused": "REFUSED", "killed": "KILLED", "aborted": "ABORTED",
                "unfinished": "UNFINISHED"}[self.kind]  # fmt: skip
        text = head if self.kind == "completed" else f"{head}: {self.reason}"
        return f"{text}; then {self.then}" if self.then else text


@dataclass(frozen=True)
class FlightPlan:
    """What the core flies, and under which limits."""

    trajectory_from: Callable[[tuple[float, float, float]], Trajectory]
    """The reference from the first pose's ground point; a MissionError refuses it."""
    guard: GuardLimits
    rate_hz: float
    """Ticks a second: the fixed rate, or the pose rate when ticking on mocap."""
    hover_thrust: float
    """Normalised: what the stand-by setpoint holds an airborne vehicle with."""
    on_mocap: bool = False
    """A tick per new pose, stepping by the measured interval (bounded by
    :attr:`step_bounds`); else a tick per deadline, stepping by ``1 / rate_hz``."""
    step_bounds: tuple[float, float] = (0.0, math.inf)
    disturbances: Sequence[Disturbance] = ()
    tracking_window: tuple[float, float] = (0.0, math.inf)
    """Mission time the vehicle must be in the air (and is scored)."""
    window_of: Callable[[], tuple[float, float]] | None = None
    """The tracking window as it grows, for a reference that does (a script's,
    :mod:`groundctl.api`); None: :attr:`tracking_window`."""
    rate_window: tuple[float, float] | None = None
    """The pose stream's rate window, if not the guard's mocap one."""
    excitation: Callable[[float], tuple[float, float, float]] | None = None
    """Mission time → (roll rad, pitch rad, normalised thrust) added to every setpoint."""
    disarm_timeout: float = 30.0
    """s after landing starts for the vehicle to disarm."""
    gates: GateSettings = field(default_factory=GateSettings)

    @classmethod
    def for_mission(
        cls,
        mission: Mission,
        rate_hz: float,
        hover_thrust: float,
        duration: float | None = None,
        **options: Any,
    ) -> FlightPlan:
        """``mission``'s reference (refused if it leaves the guard's limits from where the
        vehicle stands), guard, schedule and scored window, flown for ``duration`` s at
        most; ``options`` are the other fields."""

        def trajectory_from(start: tuple[float, float, float]) -> Trajectory:
            mission.check_reference(start)
            trajectory = mission.trajectory(start)
            if duration is None or duration >= trajectory.duration:
                return trajectory
            return _Shortened(trajectory, duration)

        start, end = mission.tracking_window()
        window = (start, end if duration is None else min(end, duration))
        options.setdefault("disturbances", tuple(mission.disturbances))
        return cls(trajectory_from, mission.guard, rate_hz, hover_thrust,
                   tracking_window=window, **options)  # fmt: skip


class _Shortened:
    """A trajectory flown for part of its length."""

    def __init__(self, trajectory: Trajectory, duration: float) -> None:
        self.at = trajectory.at
        self.duration = duration


class FlightCore:
    """One flight's decisions; see the module docstring for how it is driven."""

    def __init__(
        self,
        plan: FlightPlan,
        controller: OuterLoopController,
        clock: Callable[[], float] | None = None,
    ) -> None:
        """``clock`` (s, e.g. ``time.perf_counter``) times the controller's steps."""
        self.plan = plan
        self.controller = controller
        self.clock = clock
        self.phase = Phase.PREFLIGHT
        self.outcome = Outcome("unfinished", "")
        self.finished = False
        self.authority = Authority()
        self.trajectory: Trajectory | None = None
        self.began = math.nan
        """``now`` at OFFBOARD's acceptance: mission time 0."""
        self.t = 0.0
        self.schedule = sorted(plan.disturbances, key=lambda d: d.at)
        self.dt = 1.0 / plan.rate_hz
        self.serial = 0
        self.pending: dict[int, Command] = {}
        self.since = math.nan
        """``now`` when the current phase began."""
        self.arm_started = math.nan
        self.retry_at = math.inf
        self.stepped_on: PoseSample | None = None
        self.previous_stamp: float | None = None
        self.unsettled: TickRow | None = None
        self.land_when_held = False
        self.ground_since: float | None = None
        self.pose: PoseSample | None = None
        self.status: VehicleStatus | None = None
        self.gates: list[Gate] = []
        """The gates' newest judgement (PREFLIGHT)."""
        self.gates_began = math.nan
        self.gates_passing = math.nan
        """``now`` since which every gate has passed."""
        self.intervals: list[float] = []
        self.last_arrival: float | None = None
        self.disagreement = Disagreement()

    # -- inputs ------------------------------------------------------------------------
    def tick(
        self,
        now: float,
        pose: PoseSample | None,
        pose_rate: float,
        status: VehicleStatus,
        deadline: float | None = None,
        mocap: PoseSample | None = None,
    ) -> Actions:
        """A new pose (or, at fixed rate, the tick's ``deadline``): the phase's work.
        ``mocap``: the mocap's pose beside a pose that is not (``--position-source
        telemetry``), which the gates compare with it."""
        acts = self.observe(now, status)
        self.pose, self.status = pose, status
        if self.phase == Phase.MISSION:
            self._mission(now, pose, pose_rate, status, deadline, acts, mocap)
        elif self.phase == Phase.PREFLIGHT:
            self._preflight(now, pose, pose_rate, status, acts, mocap)
        elif self.phase in (Phase.ARMING, Phase.OFFBOARD):
            self._stand_by(now, pose, status, acts)
        elif self.phase in (Phase.HOLD, Phase.FAILSAFE):
            if now - self.since >= self.plan.guard.land_after_hold:
                held = f"{self.plan.guard.land_after_hold:g} s in hold"
                self._land(now, acts, f"{held}: landing")
        elif self.phase == Phase.LANDING:
            self._landing(now, status, acts)
        return acts

    def settle(self) -> None:
        """Finish the controller's step of the last tick, after its setpoint went out."""
        row, self.unsettled = self.unsettled, None
        if row is None:
            return
        begun = self.clock() if self.clock is not None else math.nan
        self.controller.settle()
        if self.clock is not None:
            row.step_us += (self.clock() - begun) * 1e6

    def observe(self, now: float, status: VehicleStatus) -> Actions:
        """Telemetry changed: is groundctl still in charge?"""
        acts = Actions()
        before, self.status = self.status, status
        if self.finished:
            return acts
        if self.phase == Phase.YIELDED:
            if not status.armed:
                acts.events.append("the vehicle disarmed: the flight is over")
                self.finished = True
            return acts
        if self.phase in (Phase.PREFLIGHT, Phase.REFUSED):
            return acts
        if not status.armed and self.phase in (Phase.HOLD, Phase.FAILSAFE, Phase.LANDING):
            self._to(Phase.LANDED, now, acts, "landed and disarmed")
            self.finished = True
            return acts
        cause = self.authority.judge(status.armed, status.mode, now)
        if cause is None:
            return acts
        on_the_ground = before is not None and before.armed and not before.in_air
        if self.phase == Phase.MISSION and on_the_ground and not status.armed:
            self._disarmed_on_the_ground(now, acts)
            return acts
        if self.phase == Phase.MISSION and status.mode in self.plan.guard.retake:
            acts.events.append(f"{cause}: re-taking control (the mission's [guard] retake)")
            self._command("offboard", acts)
            return acts
        self._yield(now, cause, acts)
        return acts

    def answered(self, command: Command, ok: bool, result: str, now: float) -> Actions:
        """The vehicle's answer to ``command`` (``result``: MAVSDK's name for it)."""
        acts = Actions()
        self.pending.pop(command.serial, None)
        mode = MODE_OF.get(command.kind)
        if mode is not None and ok:
            self.authority.accepted(mode, now)
        elif mode is not None:
            self.authority.refused(mode)
        if self.finished or self.phase == Phase.YIELDED:
            return acts
        if command.kind == "arm":
            self._armed(ok, result, now, acts)
        elif command.kind == "offboard" and self.phase == Phase.OFFBOARD:
            if ok:
                self._begin(now, acts)
            else:
                self._refuse(now, acts, f"the vehicle refused OFFBOARD: {result}")
        elif command.kind == "hold" and not ok and self.phase in (Phase.HOLD, Phase.FAILSAFE):
            self._land(now, acts, f"hold refused ({result}): landing at once")
        elif command.kind == "hold" and self.land_when_held and self.phase == Phase.LANDING:
            self.land_when_held = False
            self.retry_at = now + LAND_RETRY
            self._command("land", acts)
        elif command.kind == "land" and not ok and self.phase == Phase.LANDING:
            self.retry_at = now + LAND_RETRY
        return acts

    def abort(self, now: float) -> Actions:
        """The operator's abort: hold, then land; before arming, no flight; after a yield,
        quit (sending nothing)."""
        acts = Actions()
        if self.finished:
            return acts
        if self.phase == Phase.YIELDED:
            acts.events.append("operator quit: nothing sent, the vehicle stays with whoever has it")
            self.finished = True
        elif self.phase in (Phase.PREFLIGHT, Phase.ARMING):
            self._refuse(now, acts, "operator abort before the flight started")
        elif self.phase in (Phase.OFFBOARD, Phase.MISSION):
            self.outcome = Outcome("aborted", "operator abort", self._mission_time(now))
            hold = f"{self.plan.guard.land_after_hold:g} s"
            self._hold(Phase.HOLD, now, acts, f"operator abort: hold, then land in {hold}")
        return acts

    def kill(self, now: float) -> Actions:
        """The operator's kill: force disarm now, in the air too; after a yield as well."""
        acts = Actions()
        if self.finished or self.phase in (Phase.PREFLIGHT, Phase.REFUSED):
            return acts
        acts.release = True
        self.authority.expect_disarm()
        if self.phase == Phase.YIELDED:
            acts.events.append("KILL: force disarm (after the yield)")
        else:
            if self.outcome.kind == "unfinished":
                self.outcome = Outcome("killed", "operator kill", self._mission_time(now))
            self._to(Phase.LANDING, now, acts, "KILL: force disarm")
            self.retry_at = now + LAND_RETRY
        self._command("kill", acts)
        return acts

    # -- phases ------------------------------------------------------------------------
    def _preflight(
        self,
        now: float,
        pose: PoseSample | None,
        pose_rate: float,
        status: VehicleStatus,
        acts: Actions,
        mocap: PoseSample | None,
    ) -> None:
        """The gates (:func:`groundctl.flight.gates.judge`), then a reference from here that
        keeps the guard's limits. A failing gate has the plan's ``gates.wait`` s to pass;
        every gate must pass for ``gates.hold`` s in a row."""
        settings = self.plan.gates
        if math.isnan(self.gates_began):
            self.gates_began = now
        self._note_interval(pose)
        mocap_pose, estimate = self._compared(pose, status, mocap)
        view = GateView(now, mocap_pose, pose, estimate, status.attitude, status.health,
                        pose_rate, self.intervals, status.link_age,
                        landed=not status.in_air)  # fmt: skip
        gates = judge(view, self.plan.guard, settings, self.plan.rate_window)
        before = {g.name: g.state for g in self.gates}
        for gate in gates:  # a failure, a recovery, a skip: once each
            state = before.get(gate.name)
            if (state != gate.state and "FAIL" in (state, gate.state)) or (
                state is None and gate.state == "skipped"
            ):
                acts.events.append(gate.line)
        self.gates = gates
        failing = [g for g in gates if g.state == "FAIL"]
        if failing:
            self.gates_passing = math.nan
            if now - self.gates_began >= settings.wait:
                self._refuse(now, acts, "\n".join(g.line for g in failing))
            return
        if math.isnan(self.gates_passing):
            self.gates_passing = now
        if now - self.gates_passing < settings.hold:
            return
        assert pose is not None
        start = (float(pose.position[0]), float(pose.position[1]), 0.0)
        try:
            self.trajectory = self.plan.trajectory_from(start)
        except MissionError as err:
            return self._refuse(now, acts, f"gate reference: FAIL — {err}")
        self.authority.take_charge(status.mode)
        passed = ", ".join(g.name for g in gates if g.state == "pass")
        unjudged = "; ".join(f"{g.name} ({g.text})" for g in gates if g.state == "n/a")
        unjudged = f"; not judged: {unjudged}" if unjudged else ""
        self._to(Phase.ARMING, now, acts, f"gates passed: {passed}, reference{unjudged}")
        self.arm_started = now
        self.authority.arming()
        self._stand_by(now, pose, status, acts)
        self._command("arm", acts)

    def _note_interval(self, pose: PoseSample | None) -> None:
        """The newest second of pose intervals, for the stream's jitter."""
        if pose is None or pose.received == self.last_arrival:
            return
        if self.last_arrival is not None:
            self.intervals.append(pose.received - self.last_arrival)
            while sum(self.intervals) > 1.0:
                self.intervals.pop(0)
        self.last_arrival = pose.received

    def _compared(
        self, pose: PoseSample | None, status: VehicleStatus, mocap: PoseSample | None
    ) -> tuple[PoseSample | None, Vec | None]:
        """The mocap's pose and the vehicle's own position to compare with it."""
        if self.plan.gates.pose_is_mocap:
            return pose, status.estimate
        return mocap, (None if pose is None else pose.position)

    def _stand_by(
        self, now: float, pose: PoseSample | None, status: VehicleStatus, acts: Actions
    ) -> None:
        """Before the mission: the controller's stand-by setpoint (PX4 accepts OFFBOARD
        only on a recent one), and arming asked again while the vehicle denies it."""
        assert self.trajectory is not None
        yaw = 0.0 if pose is None else float(euler_from_quat(pose.attitude)[2])
        thrust = self.plan.hover_thrust if status.in_air else 0.0
        acts.setpoint = self.controller.standby(self.trajectory.at(0.0), yaw, thrust)
        if self.phase == Phase.ARMING and now >= self.retry_at:
            self.retry_at = math.inf
            self._command("arm", acts)

    def _armed(self, ok: bool, result: str, now: float, acts: Actions) -> None:
        if self.phase != Phase.ARMING:
            return
        if ok:
            self._to(Phase.OFFBOARD, now, acts, "armed: asking for OFFBOARD")
            self._command("offboard", acts)
        elif result == "COMMAND_DENIED" and now - self.arm_started < ARM_RETRY:
            self.retry_at = now + ARM_RETRY_EVERY  # PX4 says which check in STATUSTEXT
        else:
            self._refuse(now, acts, f"the vehicle refused to arm: {result}")

    def _begin(self, now: float, acts: Actions) -> None:
        assert self.trajectory is not None and self.pose is not None
        self.began = now
        pose = self.pose
        self.controller.reset(
            VehicleState(pose.position, pose.velocity, pose.attitude), self.trajectory.at(0.0)
        )
        self._to(Phase.MISSION, now, acts, "OFFBOARD accepted: the mission's clock starts")

    def _mission(
        self,
        now: float,
        pose: PoseSample | None,
        pose_rate: float,
        status: VehicleStatus,
        deadline: float | None,
        acts: Actions,
        mocap: PoseSample | None = None,
    ) -> None:
        """One tick of the mission: the schedule, the guard (with the vehicle's estimate
        against the mocap), the controller's command."""
        plan, trajectory = self.plan, self.trajectory
        assert trajectory is not None
        fresh = pose is not None and (not plan.on_mocap or pose is not self.stepped_on)
        if plan.on_mocap and fresh:
            assert pose is not None
            t, late = max(0.0, pose.received - self.began), now - pose.received
        elif deadline is not None:
            t, late = deadline - self.began, max(0.0, now - deadline)
        else:
            t, late = now - self.began, 0.0
        self.t = t
        if t > trajectory.duration:
            return self._land(now, acts, "trajectory complete: landing", completed=True)
        while self.schedule and self.schedule[0].at <= t:
            change = self.schedule.pop(0)
            acts.events.append(f"disturbance at {change.at:g} s: {change.summary}")
            self._command("params", acts, change.params)
        reason = guard_reason(
            plan.guard, pose, now, late if t > 1.0 else 0.0, pose_rate, status.link_age,
            plan.rate_window,
        ) or self._ground_contact(now, t, status) or self._estimate_apart(t, pose, status, mocap,
                                                                           acts)  # fmt: skip
        reference = trajectory.at(t)
        if reason is not None:
            acts.row = TickRow(t, now, pose, pose_rate, reference, None, None, late, self.dt, True,
                               status.attitude)  # fmt: skip
            self.outcome = Outcome("lost", reason, t)
            hold = f"{plan.guard.land_after_hold:g} s"
            return self._hold(
                Phase.FAILSAFE, now, acts, f"GUARD: {reason}: hold, then land in {hold}"
            )
        if not fresh:
            return None
        assert pose is not None
        step = self._step(pose)
        self.controller.land_detector(status.in_air)
        state = VehicleState(pose.position, pose.velocity, pose.attitude, status.attitude)
        begun = self.clock() if self.clock is not None else math.nan
        output = self.controller.command(step, state, reference)
        step_us = (self.clock() - begun) * 1e6 if self.clock is not None else math.nan
        setpoint = output.setpoint
        if plan.excitation is not None:
            setpoint = setpoint.perturbed(*plan.excitation(t))
        acts.setpoint = setpoint
        acts.row = self.unsettled = TickRow(
            t, now, pose, pose_rate, reference, output, setpoint, late, step, False,
            status.attitude, step_us,
        )  # fmt: skip
        return None

    def _step(self, pose: PoseSample) -> float:
        """The controller's step on a new pose: on mocap its interval on the source's
        clock (bounded), else the fixed period."""
        if not self.plan.on_mocap:
            return self.dt
        self.stepped_on = pose
        stamp = pose.source_time if pose.source_time is not None else pose.received
        step = self.dt
        if self.previous_stamp is not None:
            low, high = self.plan.step_bounds
            step = min(max(stamp - self.previous_stamp, low), high)
        self.previous_stamp = stamp
        return step

    def _estimate_apart(
        self,
        t: float,
        pose: PoseSample | None,
        status: VehicleStatus,
        mocap: PoseSample | None,
        acts: Actions,
    ) -> str | None:
        """The vehicle's own estimate against the mocap: a jump is an event, a distance
        above the guard's limit a reason to stop (PX4's Hold and Land fly on it)."""
        distance, jumped = self.disagreement.look(*self._compared(pose, status, mocap))
        if jumped is not None:
            acts.events.append(f"t = {t:.1f} s: {jumped}")
        limit = self.plan.guard.estimate_disagreement
        if distance > limit:
            return f"the vehicle's estimate is {distance:.2f} m from the mocap (limit {limit:g})"
        return None

    def window(self) -> tuple[float, float]:
        """The tracking window: the plan's, or its reference's as it grows."""
        plan = self.plan
        return plan.tracking_window if plan.window_of is None else plan.window_of()

    def _ground_contact(self, now: float, t: float, status: VehicleStatus) -> str | None:
        """On the ground inside the tracking window (the reference is in the air there),
        for longer than a touch: a crash, or a vehicle that never took off."""
        start, end = self.window()
        if status.in_air or not start <= t <= end:
            self.ground_since = None
            return None
        if self.ground_since is None:
            self.ground_since = now
        if now - self.ground_since > self.plan.guard.ground_contact:
            return "on the ground inside the mission"
        return None

    def _landing(self, now: float, status: VehicleStatus, acts: Actions) -> None:
        if now - self.since > self.plan.disarm_timeout:
            acts.events.append(f"still armed {self.plan.disarm_timeout:g} s after the flight")
            self.finished = True
            return
        heard = status.link_age < HEARD
        asking = any(c.kind in ("land", "kill") for c in self.pending.values())
        if now >= self.retry_at and heard and status.mode != "LAND" and not asking:
            self.retry_at = now + LAND_RETRY
            self._command("land", acts)

    # -- transitions -------------------------------------------------------------------
    def _to(self, phase: Phase, now: float, acts: Actions, cause: str) -> None:
        acts.events.append(f"{self.phase} → {phase}: {cause}")
        self.phase, self.since = phase, now

    def _command(
        self, kind: str, acts: Actions, params: tuple[tuple[str, float], ...] = ()
    ) -> None:
        self.serial += 1
        command = Command(kind, self.serial, params)
        self.pending[command.serial] = command
        mode = MODE_OF.get(kind)
        if mode is not None:
            self.authority.ask(mode)
        acts.commands.append(command)

    def _mission_time(self, now: float) -> float:
        return now - self.began if math.isfinite(self.began) else math.nan

    def _hold(self, phase: Phase, now: float, acts: Actions, cause: str) -> None:
        acts.release = True
        self.authority.expect_disarm()
        self._to(phase, now, acts, cause)
        self._command("hold", acts)

    def _land(self, now: float, acts: Actions, cause: str, completed: bool = False) -> None:
        """Land; from the mission, Hold first and Land once it is answered: PX4 returns to
        the mode it was in before Land when it has landed and disarmed, and left in
        OFFBOARD it refuses the next arming."""
        acts.release = True
        self.authority.expect_disarm()
        self._to(Phase.LANDING, now, acts, cause)
        self.retry_at = now + LAND_RETRY
        if completed:
            self.outcome = Outcome("completed", "completed", self._mission_time(now))
            self.land_when_held = True
            self._command("hold", acts)
        else:
            self._command("land", acts)

    def _refuse(self, now: float, acts: Actions, reason: str) -> None:
        self.outcome = Outcome("refused", reason)
        if self.phase in (Phase.ARMING, Phase.OFFBOARD):
            acts.release = True  # no stream left behind for PX4 to take OFFBOARD on
        self._to(Phase.REFUSED, now, acts, "REFUSED: " + reason.replace("\n", "; "))
        self.finished = True

    def _disarmed_on_the_ground(self, now: float, acts: Actions) -> None:
        """The vehicle disarmed itself where it stood (PX4's COM_DISARM_LAND, 2 s on the
        ground): after the scored window that ends the mission's own landing; before it
        end, the mission was not flown, a loss as the guard's ground check would call it."""
        t = self._mission_time(now)
        acts.release = True
        acts.setpoint = None
        if t >= self.window()[1]:
            self.outcome = Outcome("completed", "", t)
            self._to(Phase.LANDED, now, acts, "landed: the vehicle disarmed itself on the ground")
        else:
            reason = "disarmed on the ground inside the mission"
            self.outcome = Outcome("lost", reason, t)
            self._to(Phase.LANDED, now, acts, f"LOST: {reason} at t = {t:.1f} s")
        self.finished = True

    def _yield(self, now: float, cause: str, acts: Actions) -> None:
        """Someone else is in charge: stop streaming and send nothing more."""
        t = self._mission_time(now)
        at = f" at t = {t:.1f} s" if math.isfinite(t) else ""
        if self.outcome.kind == "unfinished":
            self.outcome = Outcome("yielded", f"{cause}{at}", t)
        else:
            self.outcome = Outcome(self.outcome.kind, self.outcome.reason, self.outcome.at,
                                   f"{cause}{at}")  # fmt: skip
        acts.release = True
        acts.setpoint = None
        self._to(Phase.YIELDED, now, acts, f"YIELDED: {cause}{at}")
        if not self.status or not self.status.armed:
            self.finished = True
