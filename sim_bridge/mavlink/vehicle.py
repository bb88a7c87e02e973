"""The simulated vehicle as a PX4 on the wire (DESIGN 5.4): pymavlink endpoints, the
commander, the navigator that flies Hold / Takeoff / Land / RTL with PX4's own position
controller, offboard setpoints, telemetry streams, parameters, external vision.

This is the I/O shell around the pure parts (:mod:`sim_bridge.sim`,
:mod:`.commander`, :mod:`.setpoints`, :mod:`.estimator`, :mod:`.params`).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from groundctl.control.baselines.px4_pid import PX4PIDConfig
from groundctl.control.registry import make_controller
from groundctl.control.rotations import (
    euler_from_quat,
    quat_from_euler,
    quat_multiply,
    rotation_from_quat,
)
from groundctl.control.types import ConfigError, G, OutputLimits, Reference, VehicleState
from labspec.px4_params import (
    AXES,
    DISTURBANCE_PARAMS,
    INT32,
    PARAM_BY_NAME,
    ParamTable,
    decode_value,
    encode_value,
)
from labspec.ranges import OutOfRangeError, check, unit_quaternion
from sim_bridge.inner.attitude import InnerLoopConfig, PX4AttitudeGains, inner_gains
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.commander import (
    ACCEPTED,
    CRITICAL,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    INFO,
    UNSUPPORTED,
    WARNING,
    Commander,
    Health,
)
from sim_bridge.mavlink.estimator import Estimate, PositionEstimator, VisionSample
from sim_bridge.mavlink.modes import FlightMode
from sim_bridge.mavlink.setpoints import (
    AttitudeTarget,
    PositionTarget,
    SetpointError,
    attitude_target,
    position_target,
)
from sim_bridge.mocap.server import MocapOptions, NatNetServer
from sim_bridge.sim import Setpoint, Simulation, SimulationConfig

Vec = np.ndarray

SLICE = 0.002
"""s of simulated time between looks at the wire (one inner-loop step)."""
TICK = 0.01
"""s between commander/navigator updates (PX4's position controller runs at 100 Hz)."""
STATUSTEXT_RATE, STATUSTEXT_BURST = 10.0, 20.0
"""STATUSTEXT a second at most, after a burst (PX4 rate-limits its own mavlink_log)."""
REFUSAL_KINDS = 256
"""Distinct refusal reasons counted by name; beyond it, "other refusals"."""
MIN_INTERVAL_US, MAX_INTERVAL_US = 1000.0, 1.0e8
"""SET_MESSAGE_INTERVAL's accepted range: at most 1 kHz, at least every 100 s."""


def _int32(value: float) -> int:
    """``value`` as an int32 wire field, saturated (never an encoding error)."""
    return int(min(max(value, -(2**31)), 2**31 - 1)) if math.isfinite(value) else 0


def _int16(value: float) -> int:
    return int(min(max(value, -(2**15)), 2**15 - 1)) if math.isfinite(value) else 0


ONBOARD_RATES = {
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ODOMETRY": 30.0,
    "GLOBAL_POSITION_INT": 50.0,
    "HIGHRES_IMU": 50.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "ALTITUDE": 10.0,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "ATTITUDE_TARGET": 10.0,
    "VFR_HUD": 10.0,
    "GPS_RAW_INT": 5.0,
    "SYSTEM_TIME": 1.0,
}
"""PX4's ``-m onboard`` defaults (the API link, 14540)."""

NORMAL_RATES = {
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "ATTITUDE_TARGET": 50.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "ALTITUDE": 1.0,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "VFR_HUD": 4.0,
    "GPS_RAW_INT": 1.0,
}
"""PX4 SITL's GCS link (14550): ``-m normal`` with SITL's 50 Hz overrides."""

SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_GEOFENCE
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
FLIGHT_SW_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # 1.16.0 official
EARTH_RADIUS = 6_378_137.0


@dataclass(frozen=True)
class VehicleOptions:
    """Everything a :class:`PX4Vehicle` is started with."""

    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    api_url: str = "udpout:127.0.0.1:14540"
    gcs_url: str | None = "udpout:127.0.0.1:14550"
    speed: float = 1.0
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)
    """Latitude, longitude (deg) and altitude AMSL (m) of the local origin."""
    params: dict[str, float] = field(default_factory=dict)
    mocap: MocapOptions | None = None
    """NatNet emission of the vehicle's pose, or None."""
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and 0.05 <= self.speed <= 100.0):
            raise ConfigError(f"speed must be in [0.05, 100] × real time, got {self.speed!r}")
        lat, lon, alt = self.home
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
            raise ConfigError(f"home must be latitude, longitude, altitude; got {self.home!r}")


@dataclass
class LinkStats:
    received: int = 0
    sent: int = 0
    malformed: int = 0
    rejected: int = 0
    window_received: int = 0
    window_sent: int = 0


class Link:
    """One MAVLink endpoint with its own stream rates and counters."""

    def __init__(self, url: str, rates: dict[str, float], name: str) -> None:
        self.url = url
        self.name = name
        self.conn = mavutil.mavlink_connection(
            url, source_system=1, source_component=1, dialect="common", autoreconnect=True
        )
        self.parser = mavlink.MAVLink(None, 1, 1)
        self.parser.robust_parsing = True
        self.default_rates = dict(rates)
        self.rates = dict(rates)
        self.next_due = {name: 0.0 for name in rates}
        self.stats = LinkStats()

    def receive(self) -> list[Any]:
        """Every message waiting now. Each UDP datagram is parsed on its own, so a
        truncated or corrupt frame costs only its datagram; bad frames are counted."""
        out: list[Any] = []
        sock = getattr(self.conn, "port", None)
        for _ in range(1000):
            try:
                data, address = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later call
                break
            if getattr(self.conn, "udp_server", False):
                self.conn.clients.add(address)
                self.conn.clients_last_alive[address] = time.time()
            out.extend(self._parse(data))
        return out

    def _parse(self, datagram: bytes) -> list[Any]:
        parser = self.parser
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        parser.have_prefix_error = False
        try:
            messages = parser.parse_buffer(datagram) or []
        except Exception:
            self.stats.malformed += 1
            return []
        good = []
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.stats.malformed += 1
            else:
                good.append(msg)
        if len(parser.buf) - parser.buf_index > 0:
            self.stats.malformed += 1  # a frame cut short at the end of the datagram
        self.stats.received += len(good)
        self.stats.window_received += len(good)
        return good

    def send(self, msg: Any) -> None:
        try:
            self.conn.mav.send(msg)
        except OSError:  # nobody listening yet (ICMP unreachable): drop, like PX4
            return
        self.stats.sent += 1
        self.stats.window_sent += 1

    def set_interval(self, name: str, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL: µs between messages, −1 off, 0 back to default."""
        if interval_us < 0:
            self.rates.pop(name, None)
        elif interval_us == 0:
            if name in self.default_rates:
                self.rates[name] = self.default_rates[name]
            else:
                self.rates.pop(name, None)
        else:
            self.rates[name] = 1e6 / interval_us
            self.next_due.setdefault(name, 0.0)

    def due(self, t: float) -> list[str]:
        names = []
        for name, hz in self.rates.items():
            if hz <= 0 or t + 1e-9 < self.next_due.get(name, 0.0):
                continue
            names.append(name)
            last = self.next_due.get(name, 0.0)
            self.next_due[name] = max(last + 1.0 / hz, t)
        return names

    def close(self) -> None:
        self.conn.close()


class PX4Vehicle:
    """The simulated quadrotor, looking like PX4 SITL to MAVSDK, MAVProxy and QGC."""

    def __init__(self, options: VehicleOptions) -> None:
        self.options = options
        self.params = ParamTable(options.params)
        # Compile (or load from numba's cache) before going on the wire, so the first
        # heartbeat is not followed by a silence of several seconds.
        Simulation(options.simulation, record=False).advance(SLICE)
        self.sim = Simulation(options.simulation, record=False)
        self.sim.armed = False
        self.vehicle = options.simulation.vehicle
        self.model = self.vehicle.known_model()
        self.commander = Commander(self.params)
        self.estimator = PositionEstimator(options.seed)
        self.links = [Link(options.api_url, ONBOARD_RATES, "api")]
        if options.gcs_url:
            self.links.append(Link(options.gcs_url, NORMAL_RATES, "gcs"))
        self.rng = np.random.default_rng(options.seed + 1)
        self.mocap = None if options.mocap is None else NatNetServer(options.mocap)
        if self.mocap is not None:
            self.mocap.streaming = bool(self.params["SIM_MOCAP_ON"])
        self.inner_config = options.simulation.inner
        self._apply_inner_params_from_config()
        for name in DISTURBANCE_PARAMS:
            if self.params[name] != PARAM_BY_NAME[name].default:
                self._apply_disturbance_param(name)
        self.estimate = self._estimate()
        self.controller: Any = None
        self.controller_active = False
        self.hold_point = self.estimate.position.copy()
        self.hold_yaw = self._yaw()
        self.takeoff_altitude = 0.0
        self.reference_z = 0.0
        self.offboard: AttitudeTarget | PositionTarget | None = None
        self.offboard_reference: Vec | None = None
        self.rate_attitude: Vec | None = None
        self.last_setpoint = Setpoint(quat_from_euler(0.0, 0.0, self.hold_yaw), 0.0)
        self.last_attitude_target: tuple[int, Vec, Vec, float] = (
            0,
            np.array([1.0, 0, 0, 0]),
            np.zeros(3),
            0.0,
        )
        self.previous_velocity = np.zeros(3)
        self.acceleration = np.zeros(3)
        self.next_tick = 0.0
        self.wall_start = time.monotonic()
        self.sim_start = 0.0
        self.next_heartbeat = self.wall_start
        self.rejected_reasons: dict[str, int] = {}
        self.statustext_budget = float(STATUSTEXT_BURST)
        self.statustext_refilled = time.monotonic()
        self.statustext_sent = self.statustext_dropped = self.stream_errors = 0
        self.said_odometry_rejection = False
        self.odometry_mocap_ignored = 0
        self._after_ack: list[Any] = []

    # -- parameters ------------------------------------------------------------------------
    def _apply_inner_params_from_config(self) -> None:
        """Publish the configured inner loop's gains as the parameter values."""
        cfg = self.inner_config
        self.params.set("SIM_INNER_LOOP", {"cfo": 0, "ieso": 1, "px4": 2}[cfg.kind])
        for axis, i in AXES:
            self.params.set(f"MCPCC_{axis}_K1", cfg.mcpcc.k1[i])
            self.params.set(f"MCPCC_{axis}_K2", cfg.mcpcc.k2[i])
            self.params.set(f"MCPCC_{axis}_HOD_C", cfg.mcpcc.hod_c[i])
            self.params.set(f"MCPCC_{axis}_OBS_W", cfg.mcpcc.observer_omega[i])

    def _inner_config_from_params(self) -> InnerLoopConfig:
        p = self.params

        def triple(fmt: str) -> tuple[float, float, float]:
            return (p[fmt.format("R")], p[fmt.format("P")], p[fmt.format("Y")])

        kind = ("cfo", "ieso", "px4")[int(p["SIM_INNER_LOOP"])]
        mcpcc = replace(
            self.inner_config.mcpcc,
            k1=triple("MCPCC_{}_K1"),
            k2=triple("MCPCC_{}_K2"),
            hod_c=triple("MCPCC_{}_HOD_C"),
            observer_omega=triple("MCPCC_{}_OBS_W"),
        )
        px4 = PX4AttitudeGains(
            attitude_p=(p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]),
            yaw_weight=p["MC_YAW_WEIGHT"],
            rate_p=(p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"]),
            rate_i=(p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"]),
            rate_d=(p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], p["MC_YAWRATE_D"]),
        )
        return replace(self.inner_config, kind=kind, mcpcc=mcpcc, px4=px4)

    def set_param(self, name: str, value: float) -> None:
        """Validate, store and apply; on an invalid value nothing changes (ConfigError)."""
        old = self.params[name]
        self.params.set(name, value)
        if name == "SIM_INNER_LOOP" or name.startswith(("MCPCC_", "MC_")):
            try:
                config = self._inner_config_from_params()
                gains = inner_gains(config, self.vehicle)
            except ConfigError:
                self.params.set(name, old)
                raise
            if config.kind != self.inner_config.kind:
                self.sim.inner_state[:] = 0.0
            self.inner_config = config
            self.sim.gains = gains
        if name in ("MPC_THR_HOVER", "MPC_TILTMAX_AIR"):
            self.controller = None  # rebuilt with the new values when next needed
        if name in DISTURBANCE_PARAMS:
            self._apply_disturbance_param(name)
        if name == "SIM_MOCAP_ON" and self.mocap is not None:
            self.mocap.streaming = bool(value)

    def _apply_disturbance_param(self, name: str) -> None:
        p = self.params
        values = {n: p[n] for n in DISTURBANCE_PARAMS}
        start = self.options.simulation.initial_position
        self.sim.apply_disturbance_param(name, values, start, self.options.seed)

    # -- state -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.sim.time

    def _yaw(self) -> float:
        return euler_from_quat(self.sim.x[6:10])[2]

    def _estimate(self) -> Estimate:
        return self.estimator.estimate(
            self.sim.time,
            self.sim.origin_position(),
            self.sim.origin_velocity(),
            int(self.params["EKF2_EV_CTRL"]),
            self.params["EKF2_EV_DELAY"],
        )

    def _health(self) -> Health:
        roll, pitch, _ = euler_from_quat(self.sim.x[6:10])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))
        return Health(self.estimate.valid, tilt, self.sim.landed)

    # -- flying ------------------------------------------------------------------------
    def _position_controller(self) -> Any:
        if self.controller is None:
            config = PX4PIDConfig(
                hover_thrust=self.params["MPC_THR_HOVER"],
                limits=OutputLimits(max_tilt=math.radians(self.params["MPC_TILTMAX_AIR"])),
            )
            self.controller = make_controller("px4-pid", self.model, TICK, config)
            self.controller_active = False
        return self.controller

    def _fly_to(self, reference: Reference) -> Setpoint:
        controller = self._position_controller()
        state = VehicleState(
            self.estimate.position, self.estimate.velocity, self.sim.x[6:10].copy()
        )
        if not self.controller_active:
            controller.reset(state, reference)
            self.controller_active = True
        sp = controller.step(TICK, state, reference).setpoint
        return Setpoint.from_euler(sp.roll, sp.pitch, sp.yaw, sp.thrust)

    def _idle(self) -> Setpoint:
        self.controller_active = False
        return Setpoint(quat_from_euler(0.0, 0.0, self._yaw()), 0.0)

    def _enter_hold(self) -> None:
        self.hold_point = self.estimate.position.copy()
        self.hold_yaw = self._yaw()

    def _navigate(self) -> Setpoint:
        """PX4's internal modes, flown by its own position controller."""
        mode, landed = self.commander.mode, self.sim.landed
        p = self.estimate.position
        if mode == modes.TAKEOFF:
            target = -self.takeoff_altitude
            self.reference_z = max(target, self.reference_z - self.params["MPC_TKO_SPEED"] * TICK)
            if abs(p[2] - target) < 0.1:
                self.commander.say(INFO, "Takeoff complete")
                self.commander.set_mode(modes.HOLD)
                self._enter_hold()
                self.hold_point[2] = target
            ref = Reference(
                np.array([self.hold_point[0], self.hold_point[1], self.reference_z]),
                yaw=self.hold_yaw,
            )
            return self._fly_to(ref)
        if landed and mode in (modes.HOLD, modes.LAND, modes.RTL, modes.OFFBOARD_MODE):
            return self._idle()
        if mode == modes.LAND:
            self.reference_z = min(self.reference_z + self.params["MPC_LAND_SPEED"] * TICK, 1.0)
            ref = Reference(
                np.array(
                    [self.hold_point[0], self.hold_point[1], max(self.reference_z, p[2] - 0.5)]
                ),
                np.array([0.0, 0.0, self.params["MPC_LAND_SPEED"]]),
                yaw=self.hold_yaw,
            )
            return self._fly_to(ref)
        if mode == modes.RTL:
            home = np.array([0.0, 0.0, -max(self.params["RTL_RETURN_ALT"], -p[2])])
            step = home - self.hold_point
            distance = float(np.linalg.norm(step))
            reach = self.params["MPC_XY_CRUISE"] * TICK
            if distance < 0.05:
                self.commander.set_mode(modes.LAND)
                self.reference_z = p[2]
            else:
                self.hold_point = self.hold_point + step * min(1.0, reach / distance)
            return self._fly_to(Reference(self.hold_point.copy(), yaw=self.hold_yaw))
        return self._fly_to(Reference(self.hold_point.copy(), yaw=self.hold_yaw))

    def _offboard_setpoint(self) -> Setpoint:
        target = self.offboard
        if isinstance(target, PositionTarget):
            return self._fly_offboard_position(target)
        if target is None or target.thrust is None:
            return self.last_setpoint
        if target.attitude is None:  # body rates only: integrate them into an attitude
            if self.rate_attitude is None:
                self.rate_attitude = self.sim.x[6:10].copy()
            w = target.body_rates * TICK / 2
            q = quat_multiply(self.rate_attitude, np.array([1.0, w[0], w[1], w[2]]))
            self.rate_attitude = q / np.linalg.norm(q)
            return Setpoint(self.rate_attitude.copy(), target.thrust, target.body_rates.copy())
        self.rate_attitude = None
        return Setpoint(target.attitude, target.thrust, target.body_rates.copy())

    def _fly_offboard_position(self, target: PositionTarget) -> Setpoint:
        if self.offboard_reference is None:
            self.offboard_reference = self.estimate.position.copy()
        if target.position is not None:
            self.offboard_reference = target.position.copy()
        elif target.velocity is not None:
            self.offboard_reference = self.offboard_reference + target.velocity * TICK
        yaw = target.yaw if target.yaw is not None else self.hold_yaw
        if target.yaw_rate is not None and target.yaw is None:
            self.hold_yaw = yaw = self.hold_yaw + target.yaw_rate * TICK
        ref = Reference(
            self.offboard_reference.copy(),
            target.velocity if target.velocity is not None else np.zeros(3),
            target.acceleration if target.acceleration is not None else np.zeros(3),
            yaw,
        )
        return self._fly_to(ref)

    def _tick(self) -> None:
        """100 Hz: estimate, commander, and the setpoint for the next 10 ms."""
        t = self.sim.time
        self.estimate = self._estimate()
        before = self.commander.mode
        was_armed = self.commander.armed
        self.commander.update(t, self.sim.landed)
        if self.commander.mode != before and self.commander.mode in (modes.HOLD, modes.POSITION):
            self._enter_hold()
        if self.commander.mode == modes.LAND and before != modes.LAND:
            self._enter_hold()
            self.reference_z = self.estimate.position[2]
        if (
            self.commander.armed
            and not self.estimate.valid
            and not self.sim.landed
            and self.commander.mode not in (modes.OFFBOARD_MODE, modes.LAND)
        ):
            self.commander.say(CRITICAL, "Failsafe: no local position, landing")
            self.commander.set_mode(modes.LAND)
            self.reference_z = self.estimate.position[2]
        self.sim.armed = self.commander.armed
        if not self.commander.armed:
            if was_armed:
                self.controller_active = False
            setpoint = self._idle()
        elif self.commander.mode == modes.OFFBOARD_MODE:
            setpoint = self._offboard_setpoint()
        else:
            self.offboard_reference = None
            setpoint = self._navigate()
        self._send_setpoint(setpoint)

    def _send_setpoint(self, setpoint: Setpoint) -> None:
        self.last_setpoint = setpoint
        self.sim.send(setpoint)

    def wall_time_of_sim(self) -> float:
        """The monotonic wall time the current sim instant stands for: after a stall the
        sim catches up, and a pose computed late must still carry its own time."""
        return self.wall_start + (self.sim.time - self.sim_start) / self.options.speed

    def advance_to(self, t_end: float) -> None:
        """Run the simulation to ``t_end`` in slices, handling the wire between them."""
        while self.sim.time + SLICE / 2 < t_end:
            self.poll()
            if self.sim.time + 1e-9 >= self.next_tick:
                self._tick()
                self.next_tick += TICK
            velocity = self.sim.origin_velocity()
            self.sim.advance(SLICE)
            self.acceleration = (self.sim.origin_velocity() - velocity) / SLICE
            if self.mocap is not None:
                self.mocap.publish(
                    self.sim.origin_position(), self.sim.x[6:10], self.wall_time_of_sim()
                )
            self._send_streams()

    # -- the wire ----------------------------------------------------------------------
    def poll(self) -> None:
        for link in self.links:
            for msg in link.receive():
                self._beat()  # on time however long a flood takes to handle
                try:
                    self.handle(link, msg)
                except OutOfRangeError as err:
                    link.stats.rejected += 1
                    self._refuse(err.reason)
                except (SetpointError, ConfigError) as err:
                    link.stats.rejected += 1
                    self._refuse(str(err))
                except Exception as err:
                    link.stats.rejected += 1
                    self._refuse(f"{msg.get_type()}: {type(err).__name__}")
        self._flush_messages()
        self._beat()

    def _beat(self) -> None:
        """HEARTBEAT on every link once a wall second."""
        now = time.monotonic()
        if now >= self.next_heartbeat:
            self.next_heartbeat = max(self.next_heartbeat + 1.0, now - 0.5)
            for link in self.links:
                self._heartbeat(link)

    def _refuse(self, reason: str, text: str | None = None) -> None:
        """Count a refusal under ``reason`` (a fixed text: at most REFUSAL_KINDS of them,
        the rest counted as "other") and tell the operator (``text``, default the
        reason) the first time and at 10, 100, 1000, … of a kind."""
        if reason not in self.rejected_reasons and len(self.rejected_reasons) >= REFUSAL_KINDS:
            reason = text = "other refusals"
        count = self.rejected_reasons.get(reason, 0)
        self.rejected_reasons[reason] = count + 1
        if count == 0 or (count >= 10 and math.log10(count).is_integer()):
            shown = text or reason
            self.commander.say(WARNING, shown if count == 0 else f"{shown} (x{count})")

    def _flush_messages(self) -> None:
        """Send the operator's messages as STATUSTEXT, no more than STATUSTEXT_RATE a
        second after a burst of STATUSTEXT_BURST (as PX4 limits its own); the others are
        counted in ``statustext_dropped``."""
        messages, self.commander.messages = self.commander.messages, []
        now = time.monotonic()
        self.statustext_budget = min(
            STATUSTEXT_BURST,
            self.statustext_budget + (now - self.statustext_refilled) * STATUSTEXT_RATE,
        )
        self.statustext_refilled = now
        for severity, text in messages:
            if self.statustext_budget < 1.0:
                self.statustext_dropped += 1
                continue
            self.statustext_budget -= 1.0
            self.statustext_sent += 1
            for link in self.links:
                link.send(link.conn.mav.statustext_encode(severity, text.encode()[:50]))

    def _targets_us(self, msg: Any) -> bool:
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return system in (0, 1) and component in (0, 1)

    def handle(self, link: Link, msg: Any) -> None:
        kind = msg.get_type()
        handler = self._HANDLERS.get(kind)
        if handler is None:
            return
        if kind not in ("PING", "TIMESYNC", "HEARTBEAT") and not self._targets_us(msg):
            return
        handler(self, link, msg)

    def _ack(self, link: Link, msg: Any, result: int) -> None:
        link.send(
            link.conn.mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _on_command(self, link: Link, msg: Any) -> None:
        command = msg.command
        params = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            params += [float(msg.x), float(msg.y), msg.z]
        else:
            params += [msg.param5, msg.param6, msg.param7]
        handler = self._COMMANDS.get(command)
        self._after_ack: list[Any] = []
        result = UNSUPPORTED if handler is None else handler(self, link, params)
        self._ack(link, msg, result)
        for reply in self._after_ack:  # the requested message follows its ACK, as PX4 does
            link.send(reply)
        self._flush_messages()

    def _cmd_set_mode(self, link: Link, p: list[float]) -> int:
        if not (math.isfinite(p[0]) and int(p[0]) & modes.CUSTOM_MODE_ENABLED):
            self.commander.say(CRITICAL, "DO_SET_MODE: custom mode flag not set")
            return DENIED
        if not (math.isfinite(p[1]) and math.isfinite(p[2])):
            return DENIED
        mode = FlightMode(int(p[1]) & 0xFF, int(p[2]) & 0xFF)
        return self._request_mode(mode)

    def _request_mode(self, mode: FlightMode) -> int:
        previous = self.commander.mode
        if mode == modes.TAKEOFF:
            self._prepare_takeoff(math.nan)
        result = self.commander.request_mode(mode, self.sim.time, self._health())
        if result == ACCEPTED and previous != self.commander.mode:
            if mode in (modes.HOLD, modes.POSITION):
                self._enter_hold()
            if mode == modes.LAND:
                self._enter_hold()
                self.reference_z = self.estimate.position[2]
            if mode == modes.OFFBOARD_MODE:
                self.offboard_reference = None
                self.rate_attitude = None
        return result

    def _prepare_takeoff(self, amsl: float) -> None:
        home_alt = self.options.home[2]
        altitude = amsl - home_alt if math.isfinite(amsl) else self.params["MIS_TAKEOFF_ALT"]
        self.takeoff_altitude = max(altitude, 0.5)
        self._enter_hold()
        self.reference_z = self.estimate.position[2]

    def _cmd_arm(self, link: Link, p: list[float]) -> int:
        force = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
        if p[0] == 1.0:
            result = self.commander.arm(self.sim.time, self._health(), force)
        elif p[0] == 0.0:
            result = self.commander.disarm(
                self.sim.time, self.sim.landed, force, "commanded" if not force else "killed"
            )
        else:
            return DENIED
        self.sim.armed = self.commander.armed
        if (
            result == ACCEPTED
            and self.commander.armed
            and self.commander.mode != modes.OFFBOARD_MODE
        ):
            self._enter_hold()
        return result

    def _cmd_takeoff(self, link: Link, p: list[float]) -> int:
        if not self.commander.armed:
            self.commander.say(CRITICAL, "Takeoff denied: disarmed")
            return DENIED
        if math.isfinite(p[6]):
            try:
                check("position", p[6] - self.options.home[2], "Takeoff altitude")
            except OutOfRangeError as err:
                self._refuse(err.reason)
                return DENIED
        self._prepare_takeoff(p[6])
        result = self.commander.request_mode(modes.TAKEOFF, self.sim.time, self._health())
        return result

    def _cmd_land(self, link: Link, p: list[float]) -> int:
        return self._request_mode(modes.LAND)

    def _cmd_rtl(self, link: Link, p: list[float]) -> int:
        return self._request_mode(modes.RTL)

    def _cmd_message_interval(self, link: Link, p: list[float]) -> int:
        name = self._message_name(p[0])
        if name is None or name not in self._BUILDERS:
            return UNSUPPORTED
        if not (p[1] in (-1.0, 0.0) or MIN_INTERVAL_US <= p[1] <= MAX_INTERVAL_US):
            self._refuse("SET_MESSAGE_INTERVAL: interval out of range")
            return DENIED
        link.set_interval(name, p[1])
        return ACCEPTED

    def _cmd_request_message(self, link: Link, p: list[float]) -> int:
        name = self._message_name(p[0])
        if name == "AUTOPILOT_VERSION":
            self._after_ack.append(self._autopilot_version(link))
            return ACCEPTED
        if name is None or name not in self._BUILDERS:
            return UNSUPPORTED
        try:
            self._after_ack.append(self._BUILDERS[name](self, link))
        except (struct.error, OverflowError, ValueError, TypeError):
            self.stream_errors += 1
            return FAILED
        return ACCEPTED

    def _cmd_capabilities(self, link: Link, p: list[float]) -> int:
        self._after_ack.append(self._autopilot_version(link))
        return ACCEPTED

    @staticmethod
    def _message_name(value: float) -> str | None:
        if not math.isfinite(value):
            return None
        cls = mavlink.mavlink_map.get(int(value))
        return None if cls is None else cls.msgname

    def _on_attitude_target(self, link: Link, msg: Any) -> None:
        rates = [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]
        thrust_body = list(getattr(msg, "thrust_body", (0.0, 0.0, 0.0)))
        target = attitude_target(msg.type_mask, list(msg.q), rates, msg.thrust, thrust_body)
        if not target.proof_of_life:
            link.stats.rejected += 1
            return
        self.commander.offboard_signal(self.sim.time)
        self.offboard = target
        att = target.attitude if target.attitude is not None else np.array([1.0, 0.0, 0.0, 0.0])
        self.last_attitude_target = (msg.type_mask, att, target.body_rates, target.thrust or 0.0)
        if self.commander.mode == modes.OFFBOARD_MODE and self.commander.armed:
            self._send_setpoint(self._offboard_setpoint())

    def _on_position_target(self, link: Link, msg: Any) -> None:
        values = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz]
        target = position_target(
            msg.type_mask, msg.coordinate_frame, values, msg.yaw, msg.yaw_rate, self._yaw()
        )
        self.commander.offboard_signal(self.sim.time)
        self.offboard = target

    def _on_vision(self, link: Link, msg: Any) -> None:
        what = "VISION_POSITION_ESTIMATE"
        position = check("position", [msg.x, msg.y, msg.z], what)
        check("angle", [msg.roll, msg.pitch, msg.yaw], what)
        self.estimator.add_vision(VisionSample(self.sim.time, position, "VISION_POSITION_ESTIMATE"))

    def _on_odometry(self, link: Link, msg: Any) -> None:
        estimator_type = msg.estimator_type
        if estimator_type == mavlink.MAV_ESTIMATOR_TYPE_MOCAP:
            self.odometry_mocap_ignored += 1  # PX4: vehicle_mocap_odometry, not fused by EKF2
            return
        if estimator_type not in (
            mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN,
            mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
            mavlink.MAV_ESTIMATOR_TYPE_VISION,
            mavlink.MAV_ESTIMATOR_TYPE_VIO,
        ):
            raise SetpointError("ODOMETRY: estimator_type unsupported")
        position = check("position", [msg.x, msg.y, msg.z], "ODOMETRY")
        if msg.frame_id in (mavlink.MAV_FRAME_LOCAL_ENU, mavlink.MAV_FRAME_LOCAL_FLU):
            position = np.array([position[1], position[0], -position[2]])
        elif msg.frame_id not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD):
            raise SetpointError("ODOMETRY: frame_id unsupported")
        unit_quaternion(msg.q, "ODOMETRY")
        self.estimator.add_vision(VisionSample(self.sim.time, position, "ODOMETRY"))

    def _on_param_request_list(self, link: Link, msg: Any) -> None:
        for name in self.params.names():
            self._param_value(link, name)

    def _on_param_request_read(self, link: Link, msg: Any) -> None:
        names = self.params.names()
        name = msg.param_id if msg.param_index < 0 else None
        if name is None and 0 <= msg.param_index < len(names):
            name = names[msg.param_index]
        if name in self.params.values:
            self._param_value(link, name)
        else:
            link.stats.rejected += 1

    def _on_param_set(self, link: Link, msg: Any) -> None:
        name = msg.param_id
        if name not in self.params.values:
            self._refuse("PARAM_SET: unknown parameter", f"Parameter {name[:30]} unknown")
            return
        spec = self.params.spec(name)
        value = (
            decode_value(msg.param_value, spec.kind)
            if msg.param_type == INT32 or spec.kind == INT32
            else msg.param_value
        )
        try:
            self.set_param(name, value)
        except ConfigError as err:
            link.stats.rejected += 1
            self._refuse(f"PARAM_SET {name}: rejected", f"{name} rejected: {err}"[:50])
        for each in self.links:
            self._param_value(each, name)

    def _param_value(self, link: Link, name: str) -> None:
        spec = self.params.spec(name)
        link.send(
            link.conn.mav.param_value_encode(
                name.encode(), encode_value(self.params[name], spec.kind), spec.kind,
                len(self.params), self.params.index(name),
            )
        )  # fmt: skip

    def _on_mission_request_list(self, link: Link, msg: Any) -> None:
        link.send(
            link.conn.mav.mission_count_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0)
            )
        )

    def _on_mission_clear(self, link: Link, msg: Any) -> None:
        link.send(
            link.conn.mav.mission_ack_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), mavlink.MAV_MISSION_ACCEPTED,
                getattr(msg, "mission_type", 0),
            )
        )  # fmt: skip

    def _on_mission_count(self, link: Link, msg: Any) -> None:
        link.send(
            link.conn.mav.mission_ack_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), mavlink.MAV_MISSION_UNSUPPORTED,
                getattr(msg, "mission_type", 0),
            )
        )  # fmt: skip

    def _on_ftp(self, link: Link, msg: Any) -> None:
        """MAVLink FTP is not offered: NAK every request (FileNotFound), so clients such as
        MAVProxy fall back to the parameter protocol at once instead of timing out."""
        payload = bytes(msg.payload)
        seq = int.from_bytes(payload[0:2], "little")
        session, opcode = payload[2], payload[3]
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2], reply[3], reply[4], reply[5] = session, 129, 1, opcode  # RSP_NAK, size 1
        reply[12] = 10  # MAV_FTP_ERR_FILENOTFOUND
        link.send(
            link.conn.mav.file_transfer_protocol_encode(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
            )
        )

    def _on_timesync(self, link: Link, msg: Any) -> None:
        if msg.tc1 == 0:
            now_ns = int(self.sim.time * 1e9) + 1
            link.send(link.conn.mav.timesync_encode(now_ns, msg.ts1))

    def _on_ping(self, link: Link, msg: Any) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            link.send(
                link.conn.mav.ping_encode(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    _HANDLERS: ClassVar[dict[str, Callable[[PX4Vehicle, Link, Any], None]]] = {}
    _COMMANDS: ClassVar[dict[int, Callable[[PX4Vehicle, Link, list[float]], int]]] = {}
    _BUILDERS: ClassVar[dict[str, Callable[[PX4Vehicle, Link], Any]]] = {}

    # -- telemetry ---------------------------------------------------------------------
    def _boot_ms(self) -> int:
        return int(self.sim.time * 1000) & 0xFFFFFFFF

    def _usec(self) -> int:
        return int(self.sim.time * 1e6)

    def _heartbeat(self, link: Link) -> None:
        c = self.commander
        if c.failsafe and c.armed:
            status = mavlink.MAV_STATE_CRITICAL
        else:
            status = mavlink.MAV_STATE_ACTIVE if c.armed else mavlink.MAV_STATE_STANDBY
        link.send(
            link.conn.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, c.mode.base_mode(c.armed),
                c.mode.custom_mode, status,
            )
        )  # fmt: skip

    def _send_streams(self) -> None:
        t = self.sim.time
        for link in self.links:
            for name in link.due(t):
                builder = self._BUILDERS.get(name)
                if builder is not None:
                    self._send_built(link, name, builder)

    def _send_built(
        self, link: Link, name: str, builder: Callable[[PX4Vehicle, Link], Any]
    ) -> None:
        """Build and send one stream message; one that cannot be encoded is counted and
        skipped, never the end of the vehicle."""
        try:
            link.send(builder(self, link))
        except (struct.error, OverflowError, ValueError, TypeError):
            self.stream_errors += 1
            self._refuse(f"{name}: not encodable")

    def _global(self, position: Vec) -> tuple[int, int, float]:
        lat0, lon0, alt0 = self.options.home
        lat = lat0 + math.degrees(position[0] / EARTH_RADIUS)
        lon = lon0 + math.degrees(position[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
        return _int32(lat * 1e7), _int32(lon * 1e7), alt0 - position[2]

    def _b_attitude(self, link: Link) -> Any:
        roll, pitch, yaw = euler_from_quat(self.sim.x[6:10])
        p, q, r = self.sim.x[10:13]
        return link.conn.mav.attitude_encode(self._boot_ms(), roll, pitch, yaw, p, q, r)

    def _b_attitude_quaternion(self, link: Link) -> Any:
        w, x, y, z = self.sim.x[6:10]
        p, q, r = self.sim.x[10:13]
        return link.conn.mav.attitude_quaternion_encode(
            self._boot_ms(), w, x, y, z, p, q, r, [0.0] * 4
        )

    def _b_local_position(self, link: Link) -> Any:
        p, v = self.estimate.position, self.estimate.velocity
        return link.conn.mav.local_position_ned_encode(self._boot_ms(), *p, *v)

    def _b_odometry(self, link: Link) -> Any:
        p, v = self.estimate.position, self.estimate.velocity
        rot = rotation_from_quat(self.sim.x[6:10])
        v_body = rot.T @ v
        nan21 = [math.nan] * 21
        return link.conn.mav.odometry_encode(
            self._usec(), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *p,
            list(self.sim.x[6:10]), *v_body, *self.sim.x[10:13], nan21, nan21, 0,
            mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100,
        )  # fmt: skip

    def _b_global_position(self, link: Link) -> Any:
        p, v = self.estimate.position, self.estimate.velocity
        lat, lon, alt = self._global(p)
        heading = int(math.degrees(self._yaw()) % 360 * 100)
        return link.conn.mav.global_position_int_encode(
            self._boot_ms(), lat, lon, _int32(alt * 1000), _int32(-p[2] * 1000),
            _int16(v[0] * 100), _int16(v[1] * 100), _int16(v[2] * 100), heading,
        )  # fmt: skip

    def _b_highres_imu(self, link: Link) -> Any:
        rot = rotation_from_quat(self.sim.x[6:10])
        specific = rot.T @ (self.acceleration - np.array([0.0, 0.0, G]))
        gyro = self.sim.x[10:13] + 0.002 * self.rng.standard_normal(3)
        accel = specific + 0.02 * self.rng.standard_normal(3)
        mag = rot.T @ np.array([0.21, 0.0, 0.43])
        altitude = self.options.home[2] - self.sim.origin_position()[2]
        pressure = 1013.25 * (1 - 2.25577e-5 * altitude) ** 5.25588
        return link.conn.mav.highres_imu_encode(
            self._usec(), *accel, *gyro, *mag, pressure, 0.0, altitude, 25.0, 0x1FFF, 0
        )

    def _b_sys_status(self, link: Link) -> Any:
        health = SENSORS
        if not self.estimate.valid:
            health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
        checks = self._health()
        prearm_ok = checks.local_position_valid and checks.tilt_deg <= 30.0
        if not prearm_ok:
            health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        present = SENSORS
        if int(self.params["EKF2_EV_CTRL"]) & 0b11:
            present |= mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            if self.estimator.vision_fresh(self.sim.time):
                health |= mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        stats = link.stats
        total = stats.received + stats.malformed
        drop = int(10000 * stats.malformed / total) if total else 0
        return link.conn.mav.sys_status_encode(
            present,
            present,
            health,
            200,
            16200,
            0,
            100,
            drop,
            min(stats.malformed, 65535),
            0,
            0,
            0,
            0,
        )

    def _landed_state(self) -> int:
        if self.sim.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.commander.mode == modes.TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.commander.mode == modes.LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _b_extended_sys_state(self, link: Link) -> Any:
        return link.conn.mav.extended_sys_state_encode(
            mavlink.MAV_VTOL_STATE_UNDEFINED, self._landed_state()
        )

    def _b_altitude(self, link: Link) -> Any:
        z = self.estimate.position[2]
        amsl = self.options.home[2] - z
        return link.conn.mav.altitude_encode(
            self._usec(), amsl, amsl, -z, -z, math.nan, -self.sim.origin_position()[2]
        )

    def _b_battery(self, link: Link) -> Any:
        cells = [4050] * 4 + [65535] * 6
        return link.conn.mav.battery_status_encode(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            32767,
            cells,
            -1,
            -1,
            -1,
            100,
        )

    def _b_home(self, link: Link) -> Any:
        lat, lon, alt = self._global(np.zeros(3))
        return link.conn.mav.home_position_encode(
            lat,
            lon,
            int(alt * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self._usec(),
        )

    def _b_origin(self, link: Link) -> Any:
        lat, lon, alt = self._global(np.zeros(3))
        return link.conn.mav.gps_global_origin_encode(lat, lon, int(alt * 1000), self._usec())

    def _b_attitude_target(self, link: Link) -> Any:
        sp = self.last_setpoint
        rates = np.zeros(3) if sp.body_rates is None else sp.body_rates
        return link.conn.mav.attitude_target_encode(
            self._boot_ms(), 0, list(sp.attitude), *rates, sp.thrust
        )

    def _b_vfr_hud(self, link: Link) -> Any:
        v = self.estimate.velocity
        heading = int(math.degrees(self._yaw()) % 360)
        throttle = int(100 * self.last_setpoint.thrust)
        altitude = self.options.home[2] - self.estimate.position[2]
        return link.conn.mav.vfr_hud_encode(
            0.0, float(np.hypot(v[0], v[1])), heading, throttle, altitude, -v[2]
        )

    def _b_gps_raw(self, link: Link) -> Any:
        lat, lon, alt = self._global(self.estimate.position)
        v = self.estimate.velocity
        fix = 3 if self.estimate.valid else 0
        return link.conn.mav.gps_raw_int_encode(
            self._usec(),
            fix,
            lat,
            lon,
            int(alt * 1000),
            50,
            80,
            int(np.hypot(v[0], v[1]) * 100),
            65535,
            12,
        )

    def _b_system_time(self, link: Link) -> Any:
        return link.conn.mav.system_time_encode(int(time.time() * 1e6), self._boot_ms())

    def _autopilot_version(self, link: Link) -> Any:
        return link.conn.mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
            0x26AC, 0x0011, 0x5EED0001,
        )  # fmt: skip

    # -- running -----------------------------------------------------------------------
    def status_line(self) -> str:
        """One line a second: mode, armed, position, and each link's traffic."""
        c = self.commander
        p = self.sim.origin_position()
        line = (
            f"t {self.sim.time:7.1f}s  {c.mode.name:<12} {'ARMED' if c.armed else 'disarmed':<8} "
            f"N {p[0]:+6.2f} E {p[1]:+6.2f} D {p[2]:+6.2f}"
        )
        for link in self.links:
            st = link.stats
            line += (
                f"  {link.name} in {st.window_received}/s out {st.window_sent}/s bad {st.malformed}"
            )
            st.window_received = st.window_sent = 0
        return line

    def run(self, stop: Callable[[], bool], status: Callable[[str], None] | None = None) -> None:
        """Fly in real time (× ``speed``) until ``stop()`` is true."""
        self.wall_start = time.monotonic()
        self.sim_start = self.sim.time
        if self.mocap is not None:
            self.mocap.publish(self.sim.origin_position(), self.sim.x[6:10], self.wall_start)
            self.mocap.start()
        next_status = self.wall_start + 1.0
        speed = self.options.speed
        while not stop():
            now = time.monotonic()
            target = self.sim_start + speed * (now - self.wall_start)
            behind = target - self.sim.time
            if behind > 1.0:  # cannot keep up: drop the backlog rather than spiral
                self.sim_start += behind - 1.0
                target = self.sim.time + 1.0
            self.advance_to(target)
            self.poll()
            if status is not None and now >= next_status:
                status(self.status_line())
                next_status += 1.0
            time.sleep(0.0005)

    def close(self) -> None:
        if self.mocap is not None:
            self.mocap.stop()
        for link in self.links:
            link.close()


PX4Vehicle._HANDLERS.update(
    {
        "COMMAND_LONG": PX4Vehicle._on_command,
        "COMMAND_INT": PX4Vehicle._on_command,
        "SET_ATTITUDE_TARGET": PX4Vehicle._on_attitude_target,
        "SET_POSITION_TARGET_LOCAL_NED": PX4Vehicle._on_position_target,
        "VISION_POSITION_ESTIMATE": PX4Vehicle._on_vision,
        "ODOMETRY": PX4Vehicle._on_odometry,
        "PARAM_REQUEST_LIST": PX4Vehicle._on_param_request_list,
        "PARAM_REQUEST_READ": PX4Vehicle._on_param_request_read,
        "PARAM_SET": PX4Vehicle._on_param_set,
        "MISSION_REQUEST_LIST": PX4Vehicle._on_mission_request_list,
        "MISSION_CLEAR_ALL": PX4Vehicle._on_mission_clear,
        "MISSION_COUNT": PX4Vehicle._on_mission_count,
        "TIMESYNC": PX4Vehicle._on_timesync,
        "FILE_TRANSFER_PROTOCOL": PX4Vehicle._on_ftp,
        "PING": PX4Vehicle._on_ping,
    }
)
PX4Vehicle._COMMANDS.update(
    {
        mavlink.MAV_CMD_DO_SET_MODE: PX4Vehicle._cmd_set_mode,
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM: PX4Vehicle._cmd_arm,
        mavlink.MAV_CMD_NAV_TAKEOFF: PX4Vehicle._cmd_takeoff,
        mavlink.MAV_CMD_NAV_LAND: PX4Vehicle._cmd_land,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: PX4Vehicle._cmd_rtl,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: PX4Vehicle._cmd_message_interval,
        mavlink.MAV_CMD_REQUEST_MESSAGE: PX4Vehicle._cmd_request_message,
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: PX4Vehicle._cmd_capabilities,
    }
)
PX4Vehicle._BUILDERS.update(
    {
        "ATTITUDE": PX4Vehicle._b_attitude,
        "ATTITUDE_QUATERNION": PX4Vehicle._b_attitude_quaternion,
        "LOCAL_POSITION_NED": PX4Vehicle._b_local_position,
        "ODOMETRY": PX4Vehicle._b_odometry,
        "GLOBAL_POSITION_INT": PX4Vehicle._b_global_position,
        "HIGHRES_IMU": PX4Vehicle._b_highres_imu,
        "SYS_STATUS": PX4Vehicle._b_sys_status,
        "EXTENDED_SYS_STATE": PX4Vehicle._b_extended_sys_state,
        "ALTITUDE": PX4Vehicle._b_altitude,
        "BATTERY_STATUS": PX4Vehicle._b_battery,
        "HOME_POSITION": PX4Vehicle._b_home,
        "GPS_GLOBAL_ORIGIN": PX4Vehicle._b_origin,
        "ATTITUDE_TARGET": PX4Vehicle._b_attitude_target,
        "VFR_HUD": PX4Vehicle._b_vfr_hud,
        "GPS_RAW_INT": PX4Vehicle._b_gps_raw,
        "SYSTEM_TIME": PX4Vehicle._b_system_time,
    }
)
