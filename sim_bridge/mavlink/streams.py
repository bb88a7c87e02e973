"""Telemetry as PX4 streams it: HEARTBEAT, PX4's onboard and GCS stream rates, and one
builder per message; a value that does not fit its field is saturated or the message
counted and skipped, never the end of the vehicle."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundctl.control.rotations import euler_from_quat, rotation_from_quat
from groundctl.control.types import G
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.wire import Link

Vec = np.ndarray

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


def _int32(value: float) -> int:
    """``value`` as an int32 wire field, saturated (never an encoding error)."""
    return int(min(max(value, -(2**31)), 2**31 - 1)) if math.isfinite(value) else 0


def _int16(value: float) -> int:
    return int(min(max(value, -(2**15)), 2**15 - 1)) if math.isfinite(value) else 0


class TelemetryStreams:
    """Mixin of :class:`~sim_bridge.mavlink.vehicle.PX4Vehicle`: builders (looked up in
    its ``_BUILDERS``) read its ``sim``, ``estimate``, ``commander`` and
    ``last_setpoint``."""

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

    def _send_built(self, link: Link, name: str, builder: Callable[[Any, Link], Any]) -> None:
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
        prearm_ok = checks.local_position_valid and checks.tilt_deg <= 30.0 and not checks.failure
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
