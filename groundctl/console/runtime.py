"""The console's flight runtime: the same session, flight loop and guard as
``groundctl fly``, on an asyncio loop of its own thread (in the flight process, see
:mod:`groundctl.console.process`). Each method hands its work to that loop and returns
at once; :meth:`ConsoleRuntime.view` copies out what the screen shows."""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Coroutine, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.console.status import LoopStats
from groundctl.control.rotations import euler_from_quat
from groundctl.flight.core import Outcome, Phase, TickRow
from groundctl.flight.gates import Gate
from groundctl.link.vehicle import TelemetrySnapshot
from groundctl.mission.schema import Disturbance, Mission
from groundctl.mission.vehicle_model import VehicleModel
from groundctl.mocap.source import MocapStats
from groundctl.runtime.flight import FlightControls, FlightOptions, FlightResult, fly
from groundctl.runtime.session import (
    FlightSetup,
    SimBridgeLink,
    VehicleSession,
    known_vehicle,
    sim_bridge,
    vehicle_session,
)

PLOT_WINDOW = 20.0
"""s of flight kept for the plots."""

SERIES = (
    "t", "x", "y", "z", "x_ref", "y_ref", "z_ref", "vx", "vy", "vz",
    "f_x", "f_y", "f_z", "roll", "pitch", "yaw", "thrust",
)  # fmt: skip
"""Per-tick values kept for the plots and the live state panel (NED, m, m/s, m/s², rad)."""


class TickBuffer:
    """The newest ``size`` ticks as rows of a preallocated array (one row written per
    tick; the screen copies them out in order)."""

    def __init__(self, size: int, width: int) -> None:
        self.rows = np.zeros((size, width))
        self.count = 0

    def append(self, row: tuple[float, ...]) -> None:
        self.rows[self.count % len(self.rows)] = row
        self.count += 1

    def clear(self) -> None:
        self.count = 0

    def ordered(self) -> np.ndarray:
        size = len(self.rows)
        if self.count <= size:
            return self.rows[: self.count].copy()
        start = self.count % size
        return np.concatenate([self.rows[start:], self.rows[:start]])


@dataclass
class FlightState:
    mission: str
    controller: str
    started: float
    t: float = 0.0
    duration: float = 0.0
    result: FlightResult | None = None
    phase: str = "preflight"
    failsafe: str | None = None
    """The guard's reason while it brings the vehicle down."""
    yielded: str | None = None
    """Who took the vehicle, and when: groundctl sends nothing more but the kill."""
    gates: tuple[tuple[str, str], ...] = ()
    """The gates before arming, (name, state), while the flight judges them."""
    error: str | None = None


@dataclass(frozen=True)
class RuntimeView:
    """A consistent copy of everything the screen draws."""

    connected: bool
    connecting: bool
    sim: bool
    telemetry: TelemetrySnapshot
    heartbeat_age: float
    mocap: MocapStats | None
    """The pose source's stats (``pose_source``: mocap, or the vehicle's own position)."""
    tracked: bool
    forwarded: int
    forward_rate: float
    loop_rate: float
    loop_jitter: float
    loop_overruns: int
    flight: FlightState | None
    series: dict[str, np.ndarray] = field(default_factory=dict)
    events: tuple[tuple[float, str], ...] = ()
    """The newest (time.monotonic(), text), oldest first."""
    event_count: int = 0
    """Events said since the start (more than ``events`` holds once it is full)."""
    origin: float = 0.0
    """time.monotonic() the console started (event times are shown from it)."""
    pose_source: str = "mocap"
    """``mocap`` or ``telemetry`` (the vehicle's LOCAL_POSITION_NED, as `fly` uses it)."""


class ConsoleRuntime:
    """Connect (starting sim-bridge in loopback with ``sim_vehicle``), then arm, fly
    missions, abort, kill and set parameters on request."""

    def __init__(
        self,
        connect_url: str,
        mocap_url: str | None,
        log_root: Path,
        position_source: str = "mocap",
        sim_vehicle: str | None = None,
        timeout: float = 60.0,
        inner: str = "cfo",
        vehicle_model: VehicleModel | None = None,
        owner_pid: int | None = None,
    ) -> None:
        """``owner_pid``: the process whose end ends the simulated vehicle (the screen's,
        when this runtime runs in a process of its own); default this one."""
        self.owner_pid = owner_pid
        self.inner = inner
        self.vehicle_model = vehicle_model
        self.connect_url = connect_url
        self.mocap_url = mocap_url
        self.log_root = log_root
        self.position_source = position_source
        self.sim_vehicle = sim_vehicle
        self.timeout = timeout
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="flight", daemon=True)
        self.session: VehicleSession | None = None
        self.connecting = False
        self._exit: contextlib.AsyncExitStack | None = None
        self._sim: contextlib.ExitStack | None = None
        self._sim_urls = SimBridgeLink("", None, 0)
        self._lock = threading.Lock()
        self._event_lock = threading.Lock()
        self._event_count = 0
        self.origin = time.monotonic()
        self._events: deque[tuple[float, str]] = deque(maxlen=500)
        self._ticks = TickBuffer(int(PLOT_WINDOW * 250), len(SERIES))
        self.loop_stats = LoopStats()
        self.flight: FlightState | None = None
        self.controls: FlightControls | None = None
        self._flight_task: concurrent.futures.Future[Any] | None = None
        self._forward_marks: deque[tuple[float, int]] = deque(maxlen=50)

    # -- plumbing ----------------------------------------------------------------------
    def start(self) -> None:
        self.thread.start()

    def submit(self, work: Coroutine[Any, Any, Any]) -> concurrent.futures.Future[Any]:
        """Run ``work`` on the flight loop; failures land in the message log."""
        future = asyncio.run_coroutine_threadsafe(work, self.loop)

        def report(done: concurrent.futures.Future[Any]) -> None:
            err = None if done.cancelled() else done.exception()
            if err is not None:
                where = traceback.extract_tb(err.__traceback__)[-1] if err.__traceback__ else None
                at = f" (at {Path(where.filename).name}:{where.lineno})" if where else ""
                self.say(f"ERROR: {type(err).__name__}: {err}{at}")

        future.add_done_callback(report)
        return future

    def say(self, text: str) -> None:
        """Into the message log (from any thread)."""
        with self._event_lock:
            self._events.append((time.monotonic(), text))
            self._event_count += 1

    @property
    def flying(self) -> bool:
        return self._flight_task is not None and not self._flight_task.done()

    # -- connection --------------------------------------------------------------------
    def connect(self) -> concurrent.futures.Future[Any]:
        return self.submit(self._connect())

    async def _connect(self) -> None:
        if self.session is not None or self.connecting:
            self.say("already connected" if self.session else "already connecting")
            return
        self.connecting = True
        try:
            connect_url, mocap_url = self.connect_url, self.mocap_url
            if self.sim_vehicle is not None and self._sim is None:
                self.say(f"starting sim-bridge ({self.sim_vehicle}) in loopback")
                sim = contextlib.ExitStack()
                self._sim_urls = sim.enter_context(
                    sim_bridge(
                        self.sim_vehicle,
                        self.position_source == "mocap",
                        self.inner,
                        owner_pid=self.owner_pid,
                    )
                )
                self._sim = sim
            if self._sim is not None:
                connect_url, mocap_url = self._sim_urls.mavlink, self._sim_urls.mocap
            self.say(f"connecting to {connect_url}, pose from {self.position_source}")
            stack = contextlib.AsyncExitStack()
            self.session = await stack.enter_async_context(
                vehicle_session(
                    connect_url, mocap_url, self.position_source, self.say, self.timeout
                )
            )
            self._exit = stack
            self.say("connected")
        finally:
            self.connecting = False

    def stop_sim(self) -> None:
        """Stop sim-bridge (the vehicle goes silent: the console must say COMM LOST)."""
        if self._sim is not None:
            self._sim.close()
            self._sim = None
            self.say("sim-bridge stopped")

    def close(self, timeout: float = 15.0) -> None:
        """Abort a flight in progress, disconnect, stop sim-bridge and the loop."""
        if self.flying:
            self.abort()
            with contextlib.suppress(Exception):
                self._wait_flight(timeout)

        async def shut() -> None:
            if self._exit is not None:
                await self._exit.aclose()
                self._exit = None
                self.session = None

        if self.thread.is_alive():
            with contextlib.suppress(Exception):
                asyncio.run_coroutine_threadsafe(shut(), self.loop).result(timeout)
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(timeout)
        self.stop_sim()

    def _wait_flight(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while self.flying and time.monotonic() < deadline:
            time.sleep(0.05)

    # -- commands ----------------------------------------------------------------------
    def _need_link(self) -> VehicleSession | None:
        if self.session is None:
            self.say("not connected: press c")
        return self.session

    def command(self, name: str) -> None:
        """``arm``, ``disarm``, ``takeoff``, ``land`` or ``hold``: one MAVSDK action."""
        session = self._need_link()
        if session is None:
            return
        if self.flying and name != "land":
            self.say(f"{name}: a mission is flying; abort it first (x)")
            return
        self.submit(getattr(session.link, name)())

    def kill(self) -> None:
        """Force disarm now (in the air too). During a mission the flight loop does it,
        so it stops streaming first."""
        session = self._need_link()
        if session is None:
            return
        if self.flying and self.controls is not None:
            self.loop.call_soon_threadsafe(self.controls.kill.set)
        else:
            self.submit(session.link.kill())

    def abort(self) -> None:
        if self.flying and self.controls is not None:
            self.say("abort: hold, then land")
            self.loop.call_soon_threadsafe(self.controls.abort.set)
        else:
            self.say("abort: no mission is flying")

    def set_param(self, name: str, value: float, integer: bool) -> concurrent.futures.Future[Any]:
        session = self._need_link()
        if session is None:
            raise ConnectionError("not connected")
        return self.submit(session.link.set_param(name, value, integer))

    def params(self) -> concurrent.futures.Future[Any]:
        session = self._need_link()
        if session is None:
            raise ConnectionError("not connected")
        return self.submit(session.link.all_params())

    def apply(self, change: Disturbance) -> None:
        """A live change of the simulated world (SIM_* parameters, in order)."""
        session = self._need_link()
        if session is None:
            return
        if self.sim_vehicle is None:
            self.say("disturbances apply to the simulator only (--sim)")
            return
        self.say(f"sim: {change.summary or 'change'}")

        async def set_all() -> None:
            for name, value in change.params:
                await session.link.set_param(name, value)

        self.submit(set_all())

    def gust(self, change: Disturbance, after: Disturbance, seconds: float) -> None:
        """``change`` now, ``after`` ``seconds`` later (a gust and the wind it leaves)."""
        self.apply(change)
        self.loop.call_soon_threadsafe(self.loop.call_later, seconds, self.apply, after)

    # -- missions ----------------------------------------------------------------------
    def start_mission(self, mission: Mission, controller: str) -> bool:
        session = self._need_link()
        if session is None:
            return False
        if self.flying:
            self.say("a mission is already flying")
            return False
        with self._lock:
            self._ticks.clear()
            self.loop_stats = LoopStats()
        self.flight = FlightState(mission.name, controller, time.monotonic())
        self.say(f"mission {mission.name} with {controller}: arming")
        self._flight_task = self.submit(self._fly(session, mission, controller, self.flight))
        return True

    async def _fly(
        self, session: VehicleSession, mission: Mission, controller: str, state: FlightState
    ) -> None:
        self.controls = FlightControls()
        model, vehicle_file = known_vehicle(mission, FlightSetup(vehicle_model=self.vehicle_model))

        def on_gates(gates: list[Gate]) -> None:
            with self._lock:
                state.gates = tuple((g.name, g.state) for g in gates)

        def on_phase(phase: Phase, outcome: Outcome) -> None:
            with self._lock:
                state.phase = phase.value
                if phase != Phase.PREFLIGHT:
                    state.gates = ()
                if phase == Phase.FAILSAFE:
                    state.failsafe = outcome.reason
                elif phase == Phase.YIELDED:
                    state.yielded = outcome.then or outcome.reason

        options = session.flight_options(FlightOptions(
            controller, self.position_source, apply_disturbances=self.sim_vehicle is not None,
            attitude_loop=vehicle_file.attitude_loop if vehicle_file is not None else None,
            receipts_port=self._sim_urls.receipts_port if self._sim is not None else None,
            on_phase=on_phase, on_gates=on_gates,
        ))  # fmt: skip
        try:
            result = await fly(
                mission, session.link, session.source, model, self.log_root, options,
                self.controls, self._on_tick, session.witness,
            )  # fmt: skip
        except Exception as err:  # fly() has said why; keep it for the screen
            with self._lock:
                state.error = f"{type(err).__name__}: {err}"
            return
        finally:
            with self._lock:
                state.failsafe = None
        with self._lock:
            state.result = result
        m = result.metrics
        self.say(f"flight {result.reason}: log {result.folder}")
        if "rmse_m" in m:
            self.say(
                f"metrics: RMSE {m['rmse_m']:.4f} m, max |e| "
                f"{', '.join(f'{e:.3f}' for e in m['max_err_m'])} m, "
                f"success {'yes' if m.get('success') else 'no'}"
            )

    def _on_tick(self, tick: TickRow, duration: float) -> None:
        """On the control loop: store and return."""
        assert tick.sample is not None and tick.output is not None and tick.setpoint is not None
        p, r = tick.sample.position, tick.reference.position
        v, f_hat = tick.sample.velocity, tick.output.internals.f_hat
        roll, pitch, yaw = euler_from_quat(tick.sample.attitude)
        row = (
            tick.t, p[0], p[1], p[2], r[0], r[1], r[2], v[0], v[1], v[2],
            f_hat[0], f_hat[1], f_hat[2], roll, pitch, yaw, tick.setpoint.attitude_thrust()[3],
        )  # fmt: skip
        with self._lock:
            self._ticks.append(row)
            self.loop_stats.add(tick.t, tick.late, tick.step_dt)
            if self.flight is not None:
                self.flight.t, self.flight.duration = tick.t, duration

    # -- the screen's copy ---------------------------------------------------------------
    def view(self, points: int = 400) -> RuntimeView:
        """The screen's copy, with at most ``points`` ticks of each series."""
        now = time.monotonic()
        session = self.session
        with self._lock:  # a copy and a sort: the flight thread waits < 1 ms at most
            rows = self._ticks.ordered()
            stats = self.loop_stats
            loop = (stats.rate(), stats.jitter(), stats.overruns)
            flight = None if self.flight is None else dataclasses.replace(self.flight)
        if len(rows):
            rows = rows[rows[:, 0] >= rows[-1, 0] - PLOT_WINDOW]
        if len(rows) > points:  # what the screen can draw, and the newest tick
            rows = np.concatenate([rows[:: len(rows) // points + 1], rows[-1:]])
        series = dict(zip(SERIES, rows.T, strict=True))
        events, count = self._copy_events()
        mocap, tracked, forwarded, forward_rate = None, False, 0, 0.0
        telemetry, heartbeat_age = TelemetrySnapshot(), float("inf")
        if session is not None:
            telemetry = session.link.snapshot()
            heartbeat_age = session.link.heartbeat_age(now)
            mocap = session.source.stats()
            sample = session.source.latest()
            tracked = sample is not None and sample.valid
            if session.forwarder is not None:
                forwarded = session.forwarder.stats.sent
                self._forward_marks.append((now, forwarded))
                first_t, first_n = self._forward_marks[0]
                if now - first_t > 0.5:
                    forward_rate = (forwarded - first_n) / (now - first_t)
                while len(self._forward_marks) > 2 and now - self._forward_marks[0][0] > 2.0:
                    self._forward_marks.popleft()
        return RuntimeView(
            connected=session is not None,
            connecting=self.connecting,
            sim=self.sim_vehicle is not None,
            telemetry=telemetry,
            heartbeat_age=heartbeat_age,
            mocap=mocap,
            tracked=tracked,
            forwarded=forwarded,
            forward_rate=forward_rate,
            loop_rate=loop[0] if self.flying else 0.0,
            loop_jitter=loop[1],
            loop_overruns=loop[2],
            flight=flight,
            series=series,
            events=events,
            pose_source=self.position_source,
            event_count=count,
            origin=self.origin,
        )

    def _copy_events(self) -> tuple[tuple[tuple[float, str], ...], int]:
        with self._event_lock:
            return tuple(self._events), self._event_count


@contextlib.contextmanager
def mavsdk_log_to(say: Callable[[str], None]) -> Iterator[None]:
    """MAVSDK's own log lines would scribble over the screen: its warnings and errors go
    to the message log instead, the rest nowhere."""
    from mavsdk.logging import LogLevel, log_subscribe, log_unsubscribe

    def handler(level: Any, message: str, _file: Any, _line: int) -> bool:
        if level in (LogLevel.WARN, LogLevel.ERROR):
            say(f"mavsdk: {message}")
        return True

    log_subscribe(handler)
    try:
        yield
    finally:
        log_unsubscribe()
