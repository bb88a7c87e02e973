"""A lockstep flight: the flight core (:mod:`groundctl.flight`) flying the simulated
vehicle through its autopilot (:class:`sim_bridge.autopilot.Autopilot`), on simulated
time, deterministic for a seed. It is what the bench, the tuner and campaigns fly: the
same gates, guard, hold-then-land and authority as ``groundctl fly``, with the vehicle's
answers given at once and the pose as mocap would deliver it (:class:`MocapModel`).

Per outer tick: the pose and the vehicle's status go to the core, its setpoint to the
autopilot (the transport delay of :class:`~sim_bridge.sim.SimulationConfig` applies), its
commands to the autopilot (answered on the spot), its disturbances to the simulator as
SIM_* parameters; then the physics, the inner loop and the autopilot's 100 Hz update
advance to the next tick.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from groundctl.control.filters import VelocityFilter
from groundctl.control.outer import OuterLoopController
from groundctl.control.rotations import quat_from_euler, quat_multiply
from groundctl.control.thrust import body_z_horizontal, realised_virtual_control
from groundctl.control.types import ConfigError, KnownModel, Reference, Setpoint, Vec
from groundctl.flight.core import (
    Actions,
    Command,
    FlightCore,
    FlightPlan,
    Outcome,
    Phase,
    TickRow,
    VehicleStatus,
)
from groundctl.mission.schema import GuardLimits
from groundctl.mocap.source import PoseSample
from labspec.px4_params import DISTURBANCE_PARAMS, ParamTable
from sim_bridge.autopilot import TICK, Autopilot
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.commander import ACCEPTED
from sim_bridge.mavlink.setpoints import AttitudeTarget, PositionTarget
from sim_bridge.sim import MocapModel, Simulation, SimulationLog

MODE_NAMES = {
    modes.HOLD: "HOLD", modes.LAND: "LAND", modes.OFFBOARD_MODE: "OFFBOARD",
    modes.RTL: "RETURN_TO_LAUNCH", modes.TAKEOFF: "TAKEOFF", modes.MISSION: "MISSION",
    modes.POSITION: "POSCTL", modes.FlightMode(modes.ALTCTL): "ALTCTL",
    modes.FlightMode(modes.MANUAL): "MANUAL",
}  # fmt: skip
"""PX4's modes as MAVSDK names them, which is how the core hears them on a live link."""
RATE_SPAN = 0.5
"""s of pose arrivals before their rate counts."""
MAX_TAIL = 60.0
"""s of simulated time after the trajectory at most (hold, landing, disarm)."""


class MocapSampler:
    """The true pose sampled per :class:`MocapModel` as the simulation advances, each
    sample arriving ``latency`` after it was taken, velocity from groundctl's own
    :class:`VelocityFilter`. The vehicle records the pose at the end of every inner
    step of an :meth:`advance` (its ``poses``); :meth:`observe` takes the frames due
    among them."""

    def __init__(self, model: MocapModel, sim: Simulation) -> None:
        self.model = model
        self.rng = np.random.default_rng(model.seed)
        self.velocity = VelocityFilter(model.velocity_cutoff_hz)
        self.pending: deque[tuple[float, Vec, Vec]] = deque()
        self.arrivals: deque[float] = deque()
        self.next_sample = sim.time
        self.current: PoseSample | None = None
        truth = sim.state()
        self._take(sim.time, truth.position, truth.attitude, first=True)
        self._deliver(self.pending.popleft(), sim.time)

    def observe(self, sim: Simulation) -> None:
        """The frames taken during the vehicle's last advance (at the ends of its steps)."""
        steps = len(sim.poses)
        start = sim.step_index - steps
        for k in range(steps):
            now = (start + k + 1) * sim.dt_inner  # the vehicle's clock at the step's end
            while now + 1e-9 >= self.next_sample:
                pose = sim.poses[k]
                self._take(now, pose[0:3], pose[3:7])

    def _take(self, now: float, position: Vec, attitude: Vec, first: bool = False) -> None:
        m = self.model
        noisy = position + m.position_noise * self.rng.standard_normal(3)
        angle = math.radians(m.attitude_noise_deg) * self.rng.standard_normal(3)
        small = np.array([1.0, angle[0] / 2, angle[1] / 2, angle[2] / 2])
        turned = quat_multiply(attitude, small / np.linalg.norm(small))
        self.next_sample += 1.0 / m.rate_hz
        if m.dropout and not first and self.rng.random() < m.dropout:
            return  # lost on the way: the next one that arrives is differenced
        self.pending.append((now, noisy, turned))  # stamped when taken

    def _deliver(self, taken: tuple[float, Vec, Vec], arrived: float) -> None:
        stamp, position, attitude = taken
        velocity = self.velocity.update(stamp, position)
        finite = math.isfinite(float(position.sum() + velocity.sum()))  # a NaN or inf sums so
        self.current = PoseSample("sim", position, attitude, velocity, finite, arrived, stamp,
                                  self.model.latency)  # fmt: skip
        self.arrivals.append(arrived)

    def pose(self, now: float) -> PoseSample:
        """The newest sample that has arrived by ``now`` (the last good one if none new)."""
        while self.pending and self.pending[0][0] + self.model.latency <= now + 1e-9:
            taken = self.pending.popleft()
            self._deliver(taken, taken[0] + self.model.latency)
        assert self.current is not None
        return self.current

    def rate(self, now: float) -> float:
        """Hz over the last second of arrivals (as the mocap source measures it); 0
        (unknown, not judged) until they span RATE_SPAN s: a live stream has run for
        a while before a flight, a simulated one starts with it."""
        while self.arrivals and self.arrivals[0] < now - 1.0:
            self.arrivals.popleft()
        if len(self.arrivals) < 3 or self.arrivals[-1] - self.arrivals[0] < RATE_SPAN:
            return 0.0
        return (len(self.arrivals) - 1) / (self.arrivals[-1] - self.arrivals[0])


class ReferenceTrajectory:
    """A reference function flown for ``duration`` s (a trajectory of no mission)."""

    def __init__(self, at: Callable[[float], Reference], duration: float) -> None:
        self.at = at
        self.duration = duration


@dataclass(frozen=True)
class LockstepFlight:
    """One lockstep flight: how it ended, what the core said, and the time series."""

    outcome: Outcome
    events: tuple[tuple[float, str], ...]
    """(mission time s, text), every transition and command answer."""
    log: SimulationLog
    """Inner-loop rows over the whole flight; outer rows (``t_outer`` in mission time)
    for the mission's ticks."""
    truth: Vec
    """True body-origin position at each outer row (n × 3)."""
    phases: tuple[Phase, ...] = field(default=())
    """The phases the flight went through, in order."""
    mission_span: tuple[float, float] = (math.nan, math.nan)
    """Simulated time (s) the mission began and ended (the core left MISSION)."""
    left_in: str = ""
    """The mode the vehicle was left in (the next flight starts from it)."""

    @property
    def mission_log(self) -> SimulationLog:
        """:attr:`log` over the mission alone (without the take-over before it and the
        hold or landing after it)."""
        return self.log.between(*self.mission_span)

    def event_time(self, text: str) -> float:
        """Mission time of the first event containing ``text`` (NaN: none)."""
        return next((t for t, said in self.events if text in said), math.nan)


def _known_accel(model: KnownModel, sp: Setpoint) -> Vec:
    """``f_k + b u`` of eq. (6) for the virtual control a setpoint encodes (eq. 3)."""
    roll, pitch, yaw, thrust = sp.attitude_thrust()
    ux, uy = body_z_horizontal(roll, pitch, yaw)
    vertical = thrust * model.max_thrust * math.cos(roll) * math.cos(pitch)
    result: Vec = model.known_accel + model.input_gain * np.array([ux, uy, vertical])
    return result


def _realised_accel(model: KnownModel, sp: Setpoint, attitude: Vec) -> Vec:
    """``f_k + b u`` of eq. (6) with ``u`` realised along ``attitude`` (eq. 3 on the
    vehicle's attitude times the commanded thrust), as the realised observer input."""
    u = realised_virtual_control(model, sp.attitude_thrust()[3], attitude)
    result: Vec = model.known_accel + model.input_gain * u
    return result


class _Outer:
    """The outer rows of a flight, with the true lumped disturbance over each tick."""

    def __init__(self, model: KnownModel) -> None:
        self.model = model
        self.rows: list[tuple[float, Vec, tuple[float, float, float, float], Vec]] = []
        self.truth: list[Vec] = []
        self.f_true: list[Vec] = []
        self.f_true_realised: list[Vec] = []
        self.previous: tuple[float, Vec, Vec, Vec] | None = None

    def add(self, row: TickRow, sim: Simulation) -> None:
        truth = sim.state()
        nan3 = np.full(3, np.nan)
        f_true, f_realised = nan3, nan3
        if self.previous is not None:
            when, velocity, known, realised = self.previous
            rate = (truth.velocity - velocity) / (sim.time - when)
            f_true, f_realised = rate - known, rate - realised
        assert row.setpoint is not None and row.output is not None
        self.previous = (sim.time, truth.velocity, _known_accel(self.model, row.setpoint),
                         _realised_accel(self.model, row.setpoint, truth.attitude))  # fmt: skip
        self.rows.append((row.t, row.reference.position, row.setpoint.attitude_thrust(),
                          row.output.internals.f_hat))  # fmt: skip
        self.truth.append(truth.position)
        self.f_true.append(f_true)
        self.f_true_realised.append(f_realised)

    def skip(self) -> None:
        """A tick without a setpoint (a guard's): the next tick's difference is unknown."""
        self.previous = None

    def arrays(self) -> dict[str, Vec]:
        n = len(self.rows)
        return {
            "t": np.array([r[0] for r in self.rows]),
            "reference": np.array([r[1] for r in self.rows]).reshape(n, 3),
            "setpoint": np.array([r[2] for r in self.rows]).reshape(n, 4),
            "f_hat": np.array([r[3] for r in self.rows]).reshape(n, 3),
            "f_true": np.array(self.f_true).reshape(n, 3),
            "f_true_realised": np.array(self.f_true_realised).reshape(n, 3),
        }


class _Vehicle:
    """The core's commands and setpoints carried out on the simulated vehicle."""

    def __init__(self, sim: Simulation, autopilot: Autopilot, params: ParamTable) -> None:
        self.sim, self.autopilot, self.params = sim, autopilot, params
        self.start = sim.config.initial_position

    def status(self) -> VehicleStatus:
        c = self.autopilot.commander
        return VehicleStatus(c.armed, MODE_NAMES.get(c.mode, c.mode.name), not self.sim.landed,
                             0.0)  # fmt: skip

    def send(self, setpoint: Setpoint) -> None:
        """As SET_ATTITUDE_TARGET or SET_POSITION_TARGET_LOCAL_NED, by its kind."""
        if setpoint.kind == "position":
            target = PositionTarget(setpoint.position, setpoint.velocity, setpoint.acceleration,
                                    setpoint.yaw, None)  # fmt: skip
            self.autopilot.position_target(target)
            return
        roll, pitch, yaw, thrust = setpoint.attitude_thrust()
        attitude = quat_from_euler(roll, pitch, yaw)
        self.autopilot.attitude_target(AttitudeTarget(attitude, np.zeros(3), thrust))

    def carry_out(self, command: Command) -> bool:
        """Do ``command``; whether the vehicle accepted it."""
        ap = self.autopilot
        if command.kind == "params":
            for name, value in command.params:  # in order: a cable's length before its mass
                self.params.set(name, value)
                values = {n: self.params[n] for n in DISTURBANCE_PARAMS}
                self.sim.apply_disturbance_param(name, values, self.start, self.sim.config.seed)
            return True
        result = {
            "arm": lambda: ap.arm(force=False),
            "offboard": lambda: ap.request_mode(modes.OFFBOARD_MODE),
            "hold": lambda: ap.request_mode(modes.HOLD),
            "land": lambda: ap.request_mode(modes.LAND),
            "kill": lambda: ap.disarm(force=True),
        }[command.kind]()
        return result == ACCEPTED


VehicleEvent = tuple[float, Callable[[Autopilot], None]]
"""Something done to the vehicle by another than groundctl at a mission time (s): another
ground station's mode command, a pilot's switch (``lambda ap: ap.request_mode(HOLD)``)."""


def fly(
    sim: Simulation,
    controller: OuterLoopController,
    plan: FlightPlan,
    measurement: MocapModel | None = None,
    params: dict[str, float] | None = None,
    others: Sequence[VehicleEvent] = (),
) -> LockstepFlight:
    """Fly ``plan`` with ``controller`` on ``sim`` through the flight core, on what mocap
    would deliver (``measurement``; None: the truth, as it is) at the plan's rate, until
    the core is done (landed, yielded or refused), the state diverges, or the trajectory
    is :data:`MAX_TAIL` s behind. ``params`` are PX4 parameters the autopilot starts with;
    ``others`` what other sources do to the vehicle, at their mission times."""
    table = ParamTable(params or {})
    pending = sorted(others, key=lambda event: event[0])
    autopilot = Autopilot(sim, table, sim.config.seed)
    vehicle = _Vehicle(sim, autopilot, table)
    core = FlightCore(plan, controller)
    outer = _Outer(sim.model)
    sampler = None if measurement is None else MocapSampler(measurement, sim)
    dt = 1.0 / plan.rate_hz
    inner_steps = round(dt / sim.dt_inner)
    if inner_steps < 1 or abs(inner_steps * sim.dt_inner - dt) > 1e-9:
        raise ConfigError(
            f"the outer loop rate ({plan.rate_hz:g} Hz) must divide the inner loop rate "
            f"({1.0 / sim.dt_inner:g} Hz)"
        )
    events: list[tuple[float, str]] = []
    phases = [core.phase]
    next_tick = sim.time
    ended = math.nan
    limit = math.inf
    outcome: Outcome | None = None
    while not core.finished:
        now = sim.time
        while pending and math.isfinite(core.began) and now - core.began >= pending[0][0] - 1e-9:
            pending.pop(0)[1](autopilot)
        pose = _truth_pose(sim) if sampler is None else sampler.pose(now)
        rate = plan.rate_hz if sampler is None else sampler.rate(now)
        acts = core.tick(now, pose, rate, vehicle.status(), deadline=now)
        _carry_out(core, vehicle, acts, now, events)
        core.settle()
        if acts.row is not None:
            if acts.row.setpoint is None:
                outer.skip()
            else:
                outer.add(acts.row, sim)
        if phases[-1] != core.phase:
            if phases[-1] == Phase.MISSION:
                ended = now
            phases.append(core.phase)
        if core.trajectory is not None and limit == math.inf and core.phase == Phase.MISSION:
            limit = sim.time + core.trajectory.duration + MAX_TAIL
        left = inner_steps
        while left:  # to the next tick, in runs between the autopilot's updates
            if sim.time + 1e-9 >= next_tick:
                autopilot.tick()
                next_tick += TICK
            run = 1
            while run < left and (sim.step_index + run) * sim.dt_inner + 1e-9 < next_tick:
                run += 1
            sim.advance(run * sim.dt_inner)
            left -= run
            if sampler is not None:
                sampler.observe(sim)
        if not math.isfinite(float(sim.x.sum())):  # a NaN or inf anywhere sums so
            outcome = Outcome("lost", "diverged (non-finite state)", core.t)
            break
        if sim.time > limit:
            outcome = Outcome(core.outcome.kind, core.outcome.reason, core.outcome.at,
                              "the simulation's time ran out")  # fmt: skip
            break
    rows = outer.arrays()
    truth = np.array(outer.truth).reshape(len(outer.truth), 3)
    span = (core.began, ended if math.isfinite(ended) else sim.time)
    return LockstepFlight(outcome or core.outcome, tuple(events), sim.log(rows), truth,
                          tuple(phases), span, vehicle.status().mode)  # fmt: skip


def fly_reference(
    sim: Simulation,
    controller: OuterLoopController,
    reference_at: Callable[[float], Reference],
    duration: float,
    rate_hz: float = 100.0,
    measurement: MocapModel | None = None,
    guard: GuardLimits | None = None,
) -> LockstepFlight:
    """:func:`fly` a reference function for ``duration`` s (no mission: no schedule, the
    whole flight scored), under ``guard`` (default: a mission's)."""
    trajectory = ReferenceTrajectory(reference_at, duration)
    plan = FlightPlan(
        lambda start: trajectory, guard or GuardLimits(), rate_hz, sim.model.hover_thrust,
        tracking_window=(0.0, duration),
    )  # fmt: skip
    return fly(sim, controller, plan, measurement)


def _truth_pose(sim: Simulation) -> PoseSample:
    state = sim.state()
    finite = bool(np.all(np.isfinite(state.position)))
    return PoseSample("sim", state.position, state.attitude, state.velocity, finite, sim.time)


def _carry_out(
    core: FlightCore, vehicle: _Vehicle, acts: Actions, now: float, events: list[tuple[float, str]]
) -> None:
    """Setpoint, then commands (each answered at once, its answer's actions carried out
    in turn); events kept in mission time."""
    began = core.began if math.isfinite(core.began) else now
    events.extend((now - began, text) for text in acts.events)
    if acts.setpoint is not None:
        vehicle.send(acts.setpoint)
    for command in acts.commands:
        ok = vehicle.carry_out(command)
        said = f"{command.kind}: {'accepted' if ok else 'COMMAND_DENIED'}"
        events.append((now - began, said))
        _carry_out(core, vehicle, core.answered(command, ok, "SUCCESS" if ok else
                                                "COMMAND_DENIED", now), now, events)  # fmt: skip
    observed = core.observe(now, vehicle.status())
    if observed.events or observed.commands:
        _carry_out(core, vehicle, observed, now, events)
