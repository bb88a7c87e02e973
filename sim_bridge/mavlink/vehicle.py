"""The simulated vehicle as a PX4 on the wire (DESIGN 5.4): pymavlink endpoints around
the autopilot (:class:`sim_bridge.autopilot.Autopilot`: commander, navigator, offboard
targets, estimate), telemetry streams, parameters, external vision.

This is the I/O shell around the pure parts (:mod:`sim_bridge.sim`,
:mod:`sim_bridge.autopilot`, :mod:`.setpoints`, :mod:`labspec.px4_params`); each concern
of the wire has its own file: :mod:`.wire` (links), :mod:`.commands`,
:mod:`.param_service` and :mod:`.streams`, mixed into :class:`PX4Vehicle` here, which
keeps the loop, the dispatch and the refusals.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundctl.control.types import ConfigError
from labspec.px4_params import DISTURBANCE_PARAMS, PARAM_BY_NAME, ParamTable
from labspec.ranges import OutOfRangeError, check, unit_quaternion
from sim_bridge.autopilot import TICK, Autopilot, SetupFaults
from sim_bridge.disturbances.hand import LIFT, HandMotion
from sim_bridge.mavlink.commander import WARNING, Commander, Health
from sim_bridge.mavlink.commands import CommandHandling
from sim_bridge.mavlink.estimator import Estimate, PositionEstimator, VisionSample
from sim_bridge.mavlink.param_service import ParameterService
from sim_bridge.mavlink.setpoints import (
    SetpointError,
    attitude_target,
    position_target,
)
from sim_bridge.mavlink.streams import NORMAL_RATES, ONBOARD_RATES, TelemetryStreams
from sim_bridge.mavlink.wire import Link, ReceiptSender
from sim_bridge.mocap.server import MocapOptions, NatNetServer
from sim_bridge.sim import Setpoint, Simulation, SimulationConfig

Vec = np.ndarray

SLICE = 0.002
"""s of simulated time between looks at the wire (one inner-loop step)."""
STATUSTEXT_RATE, STATUSTEXT_BURST = 10.0, 20.0
"""STATUSTEXT a second at most, after a burst (PX4 rate-limits its own mavlink_log)."""
REFUSAL_KINDS = 256
"""Distinct refusal reasons counted by name; beyond it, "other refusals"."""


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
    receipts: tuple[str, int] | None = None
    """Where to send setpoint receipts (:mod:`labspec.receipts`), or None."""
    hand: HandMotion | None = None
    """An operator turning the disarmed vehicle by hand (``--hand``, for lab-check)."""
    faults: SetupFaults = field(default_factory=SetupFaults)
    """The lab's set-up gone wrong on purpose (``--estimate-offset``, ``--preflight-fail``)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and 0.05 <= self.speed <= 100.0):
            raise ConfigError(f"speed must be in [0.05, 100] × real time, got {self.speed!r}")
        lat, lon, alt = self.home
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
            raise ConfigError(f"home must be latitude, longitude, altitude; got {self.home!r}")


class PX4Vehicle(CommandHandling, ParameterService, TelemetryStreams):
    """The simulated quadrotor, looking like PX4 SITL to MAVSDK, MAVProxy and QGC."""

    def __init__(self, options: VehicleOptions) -> None:
        self.options = options
        self.params = ParamTable(options.params)
        # Compile (or load from numba's cache) before going on the wire, so the first
        # heartbeat is not followed by a silence of several seconds.
        Simulation(options.simulation, record=False).advance(SLICE)
        self.sim = Simulation(options.simulation, record=False)
        self.vehicle = options.simulation.vehicle
        self.autopilot = Autopilot(self.sim, self.params, options.seed, options.faults)
        self.links = [Link(options.api_url, ONBOARD_RATES, "api")]
        if options.gcs_url:
            self.links.append(Link(options.gcs_url, NORMAL_RATES, "gcs"))
        self.receipts = None if options.receipts is None else ReceiptSender(*options.receipts)
        self.rng = np.random.default_rng(options.seed + 1)
        self.mocap = None if options.mocap is None else NatNetServer(options.mocap)
        if self.mocap is not None:
            self.mocap.streaming = bool(self.params["SIM_MOCAP_ON"])
        self.inner_config = options.simulation.inner
        self._apply_inner_params_from_config()
        for name in DISTURBANCE_PARAMS:
            if self.params[name] != PARAM_BY_NAME[name].default:
                self._apply_disturbance_param(name)
        self.stood_at = self.sim.origin_position()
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

    # -- the autopilot's state, as the wire reads it -------------------------------------
    @property
    def time(self) -> float:
        return self.sim.time

    @property
    def commander(self) -> Commander:
        return self.autopilot.commander

    @property
    def estimator(self) -> PositionEstimator:
        return self.autopilot.estimator

    @property
    def estimate(self) -> Estimate:
        return self.autopilot.estimate

    @property
    def last_setpoint(self) -> Setpoint:
        return self.autopilot.last_setpoint

    def _yaw(self) -> float:
        return self.autopilot.yaw()

    def _health(self) -> Health:
        return self.autopilot.health()

    # -- offboard setpoints --------------------------------------------------------------
    def _on_attitude_target(self, link: Link, msg: Any) -> None:
        rates = [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]
        thrust_body = list(getattr(msg, "thrust_body", (0.0, 0.0, 0.0)))
        target = attitude_target(msg.type_mask, list(msg.q), rates, msg.thrust, thrust_body)
        if not target.proof_of_life:
            link.stats.rejected += 1
            return
        if self.receipts is not None:
            self.receipts.send(getattr(msg, "received_at", math.nan), msg.q, msg.thrust)
        self.autopilot.attitude_target(target)

    def _on_manual_control(self, link: Link, msg: Any) -> None:
        self.commander.manual_signal(self.sim.time)

    def _on_position_target(self, link: Link, msg: Any) -> None:
        values = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz]
        target = position_target(
            msg.type_mask, msg.coordinate_frame, values, msg.yaw, msg.yaw_rate, self._yaw()
        )
        self.autopilot.position_target(target)

    def wall_time_of_sim(self) -> float:
        """The monotonic wall time the current sim instant stands for: after a stall the
        sim catches up, and a pose computed late must still carry its own time."""
        return self.wall_start + (self.sim.time - self.sim_start) / self.options.speed

    def advance_to(self, t_end: float) -> None:
        """Run the simulation to ``t_end`` in slices, handling the wire between them."""
        while self.sim.time + SLICE / 2 < t_end:
            self.poll()
            if self.sim.time + 1e-9 >= self.next_tick:
                self.autopilot.tick()
                self.next_tick += TICK
            velocity = self.sim.origin_velocity()
            self.sim.advance(SLICE)
            self._held()
            self.acceleration = (self.sim.origin_velocity() - velocity) / SLICE
            if self.mocap is not None:
                self.mocap.publish(
                    self.sim.origin_position(), self.sim.x[6:10], self.wall_time_of_sim()
                )
            self._send_streams()

    def _held(self) -> None:
        """``--hand``: while disarmed, the operator's hand moves the vehicle."""
        hand = self.options.hand
        if hand is None or self.commander.armed or not hand.holding(self.sim.time):
            return
        lifted = self.stood_at + np.array([0.0, 0.0, -LIFT])
        self.sim.held(lifted, hand.attitude(self.sim.time), hand.rates(self.sim.time))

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

    def _on_log_request_list(self, link: Link, msg: Any) -> None:
        """No flight logs kept (as PX4 with SDLOG_MODE -1): one LOG_ENTRY saying none."""
        link.send(link.conn.mav.log_entry_encode(0, 0, 0, 0, 0))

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
            self._wait(self.wall_start + (self.sim.time + SLICE / 2 - self.sim_start) / speed)

    def _wait(self, until: float) -> None:
        """Sleep until the next slice is due (monotonic ``until``) or a datagram arrives on
        any link, whichever comes first: no busy wait, and a setpoint is read the moment
        it lands rather than at the next slice."""
        timeout = until - time.monotonic()
        if timeout <= 0:
            return
        sockets = [s for s in (link.socket() for link in self.links) if s is not None]
        try:
            select.select(sockets, [], [], timeout)
        except (OSError, ValueError):  # a link closed under us: sleep instead
            time.sleep(timeout)

    def close(self) -> None:
        if self.receipts is not None:
            self.receipts.close()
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
        "MANUAL_CONTROL": PX4Vehicle._on_manual_control,
        "VISION_POSITION_ESTIMATE": PX4Vehicle._on_vision,
        "ODOMETRY": PX4Vehicle._on_odometry,
        "PARAM_REQUEST_LIST": PX4Vehicle._on_param_request_list,
        "PARAM_REQUEST_READ": PX4Vehicle._on_param_request_read,
        "PARAM_SET": PX4Vehicle._on_param_set,
        "MISSION_REQUEST_LIST": PX4Vehicle._on_mission_request_list,
        "MISSION_CLEAR_ALL": PX4Vehicle._on_mission_clear,
        "MISSION_COUNT": PX4Vehicle._on_mission_count,
        "TIMESYNC": PX4Vehicle._on_timesync,
        "LOG_REQUEST_LIST": PX4Vehicle._on_log_request_list,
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
