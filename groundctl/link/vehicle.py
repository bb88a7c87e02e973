"""The vehicle over MAVSDK (DESIGN 6, Link): commands with typed results, a telemetry
snapshot kept current by MAVSDK's own callbacks, and the setpoint stream.

Commands go through ``mavsdk.asyncio``. Telemetry and setpoints use MAVSDK's direct
plugins: ``set_attitude`` is a non-blocking store-and-send, where the asyncio wrappers hop
a thread pool (that stalled control ticks by 60–100 ms). MAVSDK calls its callbacks on
its own threads; each one reaches the link through one hand-off
(``call_soon_threadsafe``) and is handled on the flight's event loop, so nothing of the
flight is touched from MAVSDK's threads. The snapshot keeps its lock for readers on
other threads (the console's screen).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from groundctl.control.types import ConfigError, Setpoint, Vec
from groundctl.flight.core import VehicleStatus
from groundctl.flight.gates import VehicleHealth
from groundctl.logs.px4_log import BootClock
from groundctl.mocap.source import MocapStats, PoseSample
from labspec.ranges import obeys


@dataclass(frozen=True)
class CommandResult:
    """What the vehicle said to one command: ``result`` is MAVSDK's result name."""

    action: str
    ok: bool
    result: str
    detail: str = ""

    def __str__(self) -> str:
        if self.ok:
            return f"{self.action}: accepted"
        return f"{self.action}: {self.result}{': ' + self.detail if self.detail else ''}"


@dataclass(frozen=True)
class TelemetrySnapshot:
    """The newest telemetry; times are ``time.monotonic()`` of arrival (-inf: never)."""

    received: float = -math.inf
    armed: bool = False
    in_air: bool = False
    flight_mode: str = "UNKNOWN"
    position: Vec = field(default_factory=lambda: np.full(3, np.nan))
    velocity: Vec = field(default_factory=lambda: np.full(3, np.nan))
    position_time: float = -math.inf
    attitude: Vec = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    attitude_time: float = -math.inf
    battery_voltage: float = math.nan
    battery_percent: float = math.nan
    armable: bool = False
    """PX4's pre-arm checks pass."""
    local_position_ok: bool = False
    heartbeat_time: float = -math.inf
    messages: int = 0
    """Telemetry messages received (every kind groundctl subscribes to)."""
    uplink_loss: float = math.nan
    """Fraction of groundctl's packets the vehicle lost or could not parse, as it
    reports in SYS_STATUS.drop_rate_comm."""
    preflight_failure: str | None = None
    """PX4's newest ``Preflight Fail: …`` STATUSTEXT, without the prefix."""
    preflight_failure_time: float = -math.inf
    vision: bool | None = None
    """SYS_STATUS's vision position sensor healthy; None: not reported present."""


ATTITUDE_FRESH = 0.05
"""s the autopilot's own attitude estimate counts as current (it streams at 200 Hz)."""
POSITION_FRESH = 0.2
"""s its local position counts as current (PX4 streams it at 30 Hz to an API link)."""
FAILURE_OUTSTANDING = 3.0
"""s a ``Preflight Fail`` counts as outstanding once heard (PX4 says it when a check
starts failing and on every arming attempt); as long as PX4 reports itself not armable,
the newest one stays as the reason."""
PREFLIGHT_FAIL = "Preflight Fail:"
VISION_POSITION = 128
"""MAV_SYS_STATUS_SENSOR_VISION_POSITION."""

TELEMETRY_COLUMNS = [
    "time", "mode", "armed", "in_air", "north", "east", "down", "v_north", "v_east", "v_down",
    "qw", "qx", "qy", "qz", "battery_v",
]  # fmt: skip
"""telemetry.csv: a row per position update and per change of armed state, mode or land
detector; ``time`` is s since the flight's log began, when the newest telemetry came."""


class VehicleLink:
    """One connected vehicle. On the event loop :meth:`start` was called from,
    ``on_event`` receives every ACK, denial, mode change and STATUSTEXT as a line of text,
    ``on_position`` each position update's snapshot and ``on_status`` every change of
    armed state, mode or land detector."""

    def __init__(
        self,
        system: Any,
        on_event: Callable[[str], None],
        on_position: Callable[[TelemetrySnapshot], None] | None = None,
    ) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.telemetry import Telemetry

        self.system = system
        self.on_event = on_event
        self.on_position = on_position
        self.on_status: Callable[[], None] | None = None
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)
        # the same plugin instance as offboard.start() checks for a setpoint
        self._setpoints = self.offboard._plugin
        self.loop: asyncio.AbstractEventLoop | None = None
        self._telemetry = Telemetry(system._system)
        self._lock = threading.Lock()
        self._snapshot = TelemetrySnapshot()
        self._handles: list[tuple[str, Any]] = []
        self._direct = MavlinkDirect(system._system)
        self._direct_handles: list[Any] = []
        self.system_id: int | None = None
        """The autopilot's MAVLink system id, from its HEARTBEAT."""
        self.position_arrivals: deque[float] = deque(maxlen=512)
        self.boot_clock = BootClock()
        """PX4's boot time → CLOCK_MONOTONIC, for its ULog beside ticks.csv."""
        self.refused = 0
        """Telemetry values refused by :mod:`labspec.ranges` (positions, attitudes)."""

    # -- telemetry ---------------------------------------------------------------------
    def start(self) -> None:
        """Subscribe, from the event loop that will handle what MAVSDK reports; from here
        on :meth:`snapshot` follows the vehicle."""
        self.loop = asyncio.get_running_loop()
        subscriptions: dict[str, Callable[[Any], None]] = {
            "position_velocity_ned": self._on_position,
            "attitude_quaternion": self._on_attitude,
            "armed": self._on_armed,
            "in_air": self._on_in_air,
            "flight_mode": self._on_mode,
            "battery": lambda b: self._update(
                battery_voltage=float(b.voltage_v), battery_percent=float(b.remaining_percent)
            ),
            "status_text": self._on_status_text,
            "health": lambda h: self._update(
                armable=bool(h.is_armable), local_position_ok=bool(h.is_local_position_ok)
            ),
        }
        for name, handler in subscriptions.items():
            subscribe = getattr(self._telemetry, f"subscribe_{name}")
            self._handles.append(
                (name, subscribe(lambda data, _user, handler=handler: self._guarded(handler, data)))
            )
        for message, handler in (("HEARTBEAT", self._on_heartbeat),
                                 ("SYS_STATUS", self._on_sys_status),
                                 ("LOCAL_POSITION_NED", self._on_boot_time)):  # fmt: skip
            self._direct_handles.append(
                self._direct.subscribe_message(
                    message,  # each with its arrival, read on MAVSDK's thread
                    lambda m, _user, handler=handler: self._guarded(handler, (time.monotonic(), m)),
                )
            )

    def stop(self) -> None:
        for name, handle in self._handles:
            getattr(self._telemetry, f"unsubscribe_{name}")(handle)
        self._handles.clear()
        for handle in self._direct_handles:
            self._direct.unsubscribe_message(handle)
        self._direct_handles.clear()

    def _on_heartbeat(self, arrived: tuple[float, Any]) -> None:
        _, message = arrived
        if message.component_id == 1:  # the autopilot's, not a camera's or the GCS's
            self.system_id = int(message.system_id)
            self._update(heartbeat_time=time.monotonic())

    def _on_sys_status(self, arrived: tuple[float, Any]) -> None:
        _, message = arrived
        fields = json.loads(message.fields_json)
        present = int(fields.get("onboard_control_sensors_present", 0)) & VISION_POSITION
        healthy = int(fields.get("onboard_control_sensors_health", 0)) & VISION_POSITION
        self._update(
            uplink_loss=float(fields.get("drop_rate_comm", 0)) / 10000.0,
            vision=bool(healthy) if present else None,
        )

    def _on_boot_time(self, arrived: tuple[float, Any]) -> None:
        """PX4's boot clock against ours (:class:`groundctl.logs.px4_log.BootClock`),
        from the arrival taken on MAVSDK's thread, before the hand-over's delay."""
        arrival, message = arrived
        boot_ms = json.loads(message.fields_json)["time_boot_ms"]
        self.boot_clock.add(arrival, float(boot_ms) / 1000.0)

    def _on_status_text(self, status: Any) -> None:
        text = str(status.text)
        self.on_event(f"vehicle says [{status.type.name}] {text}")
        if text.startswith(PREFLIGHT_FAIL):
            failure = text[len(PREFLIGHT_FAIL) :].strip()
            self._update(preflight_failure=failure, preflight_failure_time=time.monotonic())

    def _guarded(self, handler: Callable[[Any], None], data: Any) -> None:
        """On MAVSDK's thread: hand ``data`` over to the event loop, where ``handler``
        runs; nothing else happens here."""
        if self.loop is not None:
            with contextlib.suppress(RuntimeError):  # a closed loop: nobody listens any more
                self.loop.call_soon_threadsafe(self._handle, handler, data)

    def _handle(self, handler: Callable[[Any], None], data: Any) -> None:
        try:  # one bad message must not end the flight
            handler(data)
        except Exception as err:
            self.on_event(f"telemetry callback failed: {err!r}")

    def _update(self, **values: Any) -> TelemetrySnapshot:
        with self._lock:
            self._snapshot = replace(
                self._snapshot,
                received=time.monotonic(),
                messages=self._snapshot.messages + 1,
                **values,
            )
            return self._snapshot

    def _on_position(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        now = time.monotonic()
        position = [p.north_m, p.east_m, p.down_m]
        velocity = [v.north_m_s, v.east_m_s, v.down_m_s]
        if not (obeys("position", position) and obeys("velocity", velocity)):
            with self._lock:
                self.refused += 1  # the pose source sees no new sample: it ages out
            return
        snapshot = self._update(
            position=np.array(position, dtype=np.float64),
            velocity=np.array(velocity, dtype=np.float64),
            position_time=now,
        )
        with self._lock:
            self.position_arrivals.append(now)
        if self.on_position is not None:
            self.on_position(snapshot)

    def _on_attitude(self, q: Any) -> None:
        quat = np.array([q.w, q.x, q.y, q.z], dtype=np.float64)
        norm = float(np.linalg.norm(quat))
        if not obeys("quaternion norm", norm):
            with self._lock:
                self.refused += 1  # not an attitude: keep the last one (it ages out)
            return
        self._update(attitude=quat / norm, attitude_time=time.monotonic())

    def _on_armed(self, armed: Any) -> None:
        before = self._snapshot.armed
        self._update(armed=bool(armed))
        if bool(armed) != before:
            self.on_event("armed" if armed else "disarmed")
            self._changed()

    def _on_mode(self, mode: Any) -> None:
        before = self._snapshot.flight_mode
        self._update(flight_mode=mode.name)
        if mode.name != before:
            self.on_event(f"flight mode {mode.name}")
            self._changed()

    def _on_in_air(self, in_air: Any) -> None:
        before = self._snapshot.in_air
        self._update(in_air=bool(in_air))
        if bool(in_air) != before:
            self._changed()

    def _changed(self) -> None:
        if self.on_status is not None:
            self.on_status()

    def status(self, now: float) -> VehicleStatus:
        """What the flight core hears of the vehicle at ``now``."""
        s = self.snapshot()
        attitude = s.attitude if now - s.attitude_time <= ATTITUDE_FRESH else None
        fresh = s.local_position_ok and now - s.position_time <= POSITION_FRESH
        estimate = s.position if fresh else None
        outstanding = not s.armable or now - s.preflight_failure_time <= FAILURE_OUTSTANDING
        health = VehicleHealth(
            s.armable, s.local_position_ok, s.preflight_failure if outstanding else None,
            s.battery_percent / 100.0, s.vision,
        )  # fmt: skip
        return VehicleStatus(s.armed, s.flight_mode, s.in_air, now - s.received, attitude,
                             estimate, health)  # fmt: skip

    def snapshot(self) -> TelemetrySnapshot:
        with self._lock:
            return self._snapshot

    def arrivals(self) -> tuple[list[float], int]:
        """The position updates' arrival times (the newest 512) and the values refused."""
        with self._lock:
            return list(self.position_arrivals), self.refused

    async def stream_attitude(self, rate_hz: float = 200.0) -> CommandResult:
        """Ask for ATTITUDE_QUATERNION at ``rate_hz`` (PX4's onboard default is 50 Hz):
        the realised observer input is computed on it every control tick."""
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        return await self._command(
            f"attitude stream at {rate_hz:g} Hz",
            lambda: TelemetryAsync(self.system).set_rate_attitude_quaternion(rate_hz),
        )

    async def stream_position(self, rate_hz: float) -> CommandResult:
        """Ask for LOCAL_POSITION_NED at ``rate_hz`` (PX4's onboard default is 30 Hz):
        the pose source with ``--position-source telemetry``."""
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        return await self._command(
            f"position stream at {rate_hz:g} Hz",
            lambda: TelemetryAsync(self.system).set_rate_position_velocity_ned(rate_hz),
        )

    def heartbeat_age(self, now: float | None = None) -> float:
        """s since the autopilot's last HEARTBEAT (inf: none yet)."""
        return (time.monotonic() if now is None else now) - self.snapshot().heartbeat_time

    def link_age(self, now: float | None = None) -> float:
        """s since the newest telemetry message of any kind."""
        return (time.monotonic() if now is None else now) - self.snapshot().received

    # -- commands ----------------------------------------------------------------------
    async def _command(self, action: str, call: Callable[[], Awaitable[Any]]) -> CommandResult:
        try:
            await call()
        except Exception as err:  # ActionError, OffboardError, ParamError: typed results
            result = getattr(getattr(err, "_result", None), "result", None) or getattr(
                err, "result", None
            )
            name = getattr(result, "name", type(err).__name__)
            outcome = CommandResult(action, False, str(name), str(err))
        else:
            outcome = CommandResult(action, True, "SUCCESS")
        self.on_event(str(outcome))
        return outcome

    async def arm(self) -> CommandResult:
        return await self._command("arm", self.action.arm)

    async def disarm(self) -> CommandResult:
        return await self._command("disarm", self.action.disarm)

    async def takeoff(self) -> CommandResult:
        return await self._command("takeoff", self.action.takeoff)

    async def hold(self) -> CommandResult:
        return await self._command("hold", self.action.hold)

    async def land(self) -> CommandResult:
        return await self._command("land", self.action.land)

    async def kill(self) -> CommandResult:
        """Force disarm, in the air too: motors stop at once."""
        return await self._command("kill (force disarm)", self.action.kill)

    async def start_offboard(self) -> CommandResult:
        return await self._command("offboard start", self.offboard.start)

    async def stop_offboard(self) -> CommandResult:
        """Stop the setpoint stream and leave OFFBOARD: PX4 holds position."""
        return await self._command("offboard stop (hold)", self.offboard.stop)

    async def set_param(self, name: str, value: float, integer: bool = False) -> CommandResult:
        if integer:
            return await self._command(
                f"set {name} = {int(value)}", lambda: self.param.set_param_int(name, int(value))
            )
        return await self._command(
            f"set {name} = {value:g}", lambda: self.param.set_param_float(name, float(value))
        )

    async def all_params(self) -> dict[str, tuple[float, bool]]:
        """Every parameter: name → (value, is_integer)."""
        params = await self.param.get_all_params()
        values = {p.name: (float(p.value), True) for p in params.int_params}
        values |= {p.name: (float(p.value), False) for p in params.float_params}
        return dict(sorted(values.items()))

    def set_global_origin(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """SET_GPS_GLOBAL_ORIGIN: a vehicle on vision alone (a mocap lab) has no global
        position until it is told where its local frame is; PX4 refuses to arm without one
        and cannot hold or land."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        if self.system_id is None:
            raise ConnectionError("no HEARTBEAT from the autopilot yet: its system id is unknown")
        fields = {
            "target_system": self.system_id,
            "latitude": round(lat_deg * 1e7),
            "longitude": round(lon_deg * 1e7),
            "altitude": round(alt_m * 1e3),
            "time_usec": 0,
        }
        self._direct.send_message(
            MavlinkMessage("SET_GPS_GLOBAL_ORIGIN", 0, 0, self.system_id, 0, json.dumps(fields))
        )
        self.on_event(f"global origin set: {lat_deg:.7f}, {lon_deg:.7f}, {alt_m:.1f} m")

    def send(self, setpoint: Setpoint) -> None:
        """Hand ``setpoint`` to MAVSDK, which re-sends it at 20 Hz until the next one or
        :meth:`release_setpoints`: an attitude + normalised thrust (SET_ATTITUDE_TARGET),
        or a position + velocity + acceleration for the autopilot's own position controller."""
        from mavsdk.plugins.offboard import (
            AccelerationNed,
            Attitude,
            PositionNedYaw,
            VelocityNedYaw,
        )

        if setpoint.kind == "position":
            n, e, d = (float(v) for v in setpoint.position)
            vn, ve, vd = (float(v) for v in setpoint.velocity)
            an, ae, ad = (float(v) for v in setpoint.acceleration)
            yaw_deg = math.degrees(setpoint.yaw)
            self._setpoints.set_position_velocity_acceleration_ned(
                PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, yaw_deg),
                AccelerationNed(an, ae, ad),
            )  # fmt: skip
            return
        roll, pitch, yaw = setpoint.roll, setpoint.pitch, setpoint.yaw
        self._setpoints.set_attitude(
            Attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw), setpoint.thrust)
        )

    def release_setpoints(self) -> None:
        """Stop the setpoint stream at once, MAVSDK's re-sending too, and send nothing:
        no mode change, no command (MAVSDK's own ``offboard.stop()`` asks for Hold). The
        offboard plugin is dropped and a fresh one takes its place for later flights."""
        from mavsdk.asyncio.plugins.offboard import OffboardAsync

        self._setpoints.destroy()
        self.offboard = OffboardAsync(self.system)
        self._setpoints = self.offboard._plugin


class TelemetryPoseSource:
    """The vehicle's own LOCAL_POSITION_NED and attitude as the pose source (labs without
    mocap, stock PX4 SITL): the same interface as a mocap source."""

    body = "vehicle (telemetry)"

    def __init__(self, link: VehicleLink) -> None:
        self.link = link

    async def start(self, timeout: float = 5.0) -> None:
        import asyncio

        deadline = time.monotonic() + timeout
        while not math.isfinite(self.link.snapshot().position_time):
            if time.monotonic() > deadline:
                raise ConnectionError(f"no LOCAL_POSITION_NED from the vehicle in {timeout:g} s")
            await asyncio.sleep(0.05)

    def latest(self) -> PoseSample | None:
        s = self.link.snapshot()
        if not math.isfinite(s.position_time):
            return None
        valid = bool(np.all(np.isfinite(s.position)) and np.all(np.isfinite(s.velocity)))
        return PoseSample(
            self.body, s.position, s.attitude, s.velocity, valid, s.position_time, None, None, None
        )

    def stats(self) -> MocapStats:
        now = time.monotonic()
        arrivals, refused = self.link.arrivals()
        recent = [t for t in arrivals if now - t <= 1.0]
        gaps = np.diff(recent) if len(recent) > 2 else np.zeros(0)
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 2 else 0.0
        return MocapStats(
            received=len(arrivals),
            rate_hz=float(rate),
            age=now - self.link.snapshot().position_time,
            jitter=float(np.std(gaps)) if len(gaps) else 0.0,
            dropouts=0,
            lost=0,
            malformed=0,
            refused=refused,
        )

    def on_pose(self, listener: Callable[[PoseSample], None]) -> Callable[[], None]:
        """Not offered: the control loop ticks on its own timer with this source."""
        raise ConfigError("ticking on new poses needs a mocap pose source (--tick fixed)")

    async def stop(self) -> None:
        return None
