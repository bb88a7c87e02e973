"""sim-bridge as PX4 on the wire: MAVSDK and pymavlink over real UDP on 127.0.0.1."""

from __future__ import annotations

import asyncio
import math
import os
import subprocess
import sys
import time

import pytest

from labspec.priority import VEHICLE_NICENESS
from tests.e2e.conftest import command, first, mavsdk_system, recv, run
from tests.runtime.test_priority import (
    DROP_SYS_NICE,
    may_raise_priority,
    niceness,
    no_nice_limit,
)

pytestmark = pytest.mark.timeout(600)

HOVER = 0.542  # the standard vehicle: m g / T_max
MAV_CMD_DO_SET_MODE, MAV_CMD_ARM = 176, 400
MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE = 511, 512
ACCEPTED, TEMPORARILY_REJECTED, UNSUPPORTED = 0, 1, 3
OFFBOARD_CUSTOM_MODE, HOLD_CUSTOM_MODE = 6 << 16, (3 << 24) | (4 << 16)


def attitude_q(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def test_discovery_telemetry_and_stream_rates(start_bridge):
    bridge = start_bridge("--quiet")

    async def flight() -> None:
        from mavsdk.asyncio import Autopilot, Vehicle
        from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

        async with mavsdk_system(bridge.api_port) as system:
            assert await system.autopilot_type() == Autopilot.PX4
            assert await system.vehicle_type() == Vehicle.MULTICOPTER
            telemetry = TelemetryAsync(system)
            health = await first(telemetry.subscribe_health(), lambda h: h.is_armable, 30)
            assert health.is_local_position_ok and health.is_home_position_ok
            assert await first(telemetry.subscribe_armed(), lambda a: True, 10) is False
            mode = await first(telemetry.subscribe_flight_mode(), lambda m: True, 10)
            assert mode == FlightMode.HOLD
            landed = await first(telemetry.subscribe_landed_state(), lambda s: True, 10)
            assert landed == LandedState.ON_GROUND
            pv = await first(telemetry.subscribe_position_velocity_ned(), lambda p: True, 10)
            assert abs(pv.position.down_m) < 0.1
            euler = await first(telemetry.subscribe_attitude_euler(), lambda e: True, 10)
            assert abs(euler.roll_deg) < 1.0

    run(flight())

    gcs = bridge.gcs()
    counts: dict[str, int] = {}
    begin = time.monotonic()
    while time.monotonic() - begin < 4.0:
        msg = gcs.recv_match(blocking=True, timeout=0.2)
        if msg is not None:
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    elapsed = time.monotonic() - begin
    expected = {"ATTITUDE": 50, "LOCAL_POSITION_NED": 50, "SYS_STATUS": 1, "HEARTBEAT": 1}
    for name, hz in expected.items():
        assert counts.get(name, 0) / elapsed == pytest.approx(hz, rel=0.35), (name, counts)
    ack = command(gcs, MAV_CMD_SET_MESSAGE_INTERVAL, 30, 1e6 / 5)  # ATTITUDE at 5 Hz
    assert ack is not None and ack.result == ACCEPTED
    assert command(gcs, MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1e5).result == UNSUPPORTED
    recv(gcs, "ATTITUDE", 1.0, lambda m: False)  # let the old rate drain
    n, begin = 0, time.monotonic()
    while time.monotonic() - begin < 3.0:
        if gcs.recv_match(type="ATTITUDE", blocking=True, timeout=0.2) is not None:
            n += 1
    assert n / (time.monotonic() - begin) == pytest.approx(5, rel=0.35)
    ack = command(gcs, MAV_CMD_REQUEST_MESSAGE, 148)  # AUTOPILOT_VERSION
    assert ack.result == ACCEPTED
    version = recv(gcs, "AUTOPILOT_VERSION", 5.0)
    assert version is not None and version.capabilities & 0x2000  # MAVLINK2
    assert command(gcs, 31337).result == UNSUPPORTED  # unknown commands are answered


def test_offboard_like_px4(start_bridge):
    bridge = start_bridge("--quiet")
    gcs = bridge.gcs()
    # Without a setpoint stream the vehicle refuses OFFBOARD, and says why.
    ack = command(gcs, MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert ack is not None and ack.result == TEMPORARILY_REJECTED
    assert recv(gcs, "STATUSTEXT", 5.0, lambda m: "Offboard" in m.text) is not None

    async def flight() -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync, OffboardError
        from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

        async with mavsdk_system(bridge.api_port) as system:
            telemetry, action, offboard = (
                TelemetryAsync(system),
                ActionAsync(system),
                OffboardAsync(system),
            )
            await first(telemetry.subscribe_health(), lambda h: h.is_armable, 30)
            await action.arm()
            with pytest.raises(OffboardError):
                await offboard.start()  # MAVSDK itself refuses without a setpoint
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.65))
            asked = time.monotonic()
            await offboard.start()
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5)
            assert time.monotonic() - asked < 1.5  # 1 s plus MAVSDK's own round trip
            climbing = await first(
                telemetry.subscribe_position_velocity_ned(), lambda p: p.position.down_m < -1.0, 10
            )
            start = climbing.position
            await offboard.set_attitude(Attitude(0.0, -8.0, 0.0, 0.56))  # nose down: north
            north = await first(
                telemetry.subscribe_position_velocity_ned(),
                lambda p: p.position.north_m > start.north_m + 0.5,
                10,
            )
            assert abs(north.position.east_m - start.east_m) < 0.2
            await offboard.set_attitude(Attitude(8.0, 0.0, 0.0, 0.56))  # right wing down: east
            east = await first(
                telemetry.subscribe_position_velocity_ned(),
                lambda p: p.position.east_m > north.position.east_m + 0.5,
                10,
            )
            assert east.position.down_m < -0.5
            await offboard.stop()  # MAVSDK switches to Hold
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5)

    run(flight())


def stream_attitude(conn, seconds: float, thrust: float | None, q=None) -> None:
    type_mask = 0b111 if thrust is not None else 0b111 | 64  # THROTTLE_IGNORE
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        conn.mav.set_attitude_target_send(
            0, 1, 1, type_mask, q or attitude_q(), 0.0, 0.0, 0.0, thrust or 0.0
        )
        time.sleep(0.02)
        while conn.recv_match(blocking=False) is not None:
            pass  # keep our receive buffer from overflowing (it would drop STATUSTEXT)


def stream_until(conn, kinds: str, timeout: float, where, thrust: float) -> object:
    """Stream level setpoints at 50 Hz (the vehicle stays OFFBOARD however long it takes)
    until a message of ``kinds`` satisfying ``where`` arrives; it, or None at ``timeout``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        conn.mav.set_attitude_target_send(0, 1, 1, 0b111, attitude_q(), 0.0, 0.0, 0.0, thrust)
        msg = conn.recv_match(type=kinds, blocking=True, timeout=0.02)
        if msg is not None and where(msg):
            return msg
    return None


def test_losing_the_setpoint_stream_falls_back_with_statustext(start_bridge):
    loss_t = 0.5
    bridge = start_bridge("--quiet", "--param", f"COM_OF_LOSS_T={loss_t}")
    api = bridge.api()
    stream_attitude(api, 0.5, 0.6)
    assert command(api, MAV_CMD_DO_SET_MODE, 1, 6, 0).result == ACCEPTED
    assert command(api, MAV_CMD_ARM, 1).result == ACCEPTED
    stream_attitude(api, 2.0, 0.6)
    # Attitude without thrust is no proof of life: the failsafe must still come.
    stopped = time.monotonic()
    stream_attitude(api, 0.05, None)
    text = recv(api, "STATUSTEXT", 5.0, lambda m: "offboard signal lost" in m.text)
    assert text is not None
    assert time.monotonic() - stopped <= loss_t + 0.2 + 0.05  # one extra frame of slack
    beat = recv(
        api,
        "HEARTBEAT",
        3.0,
        lambda m: m.get_srcComponent() == 1 and m.custom_mode == HOLD_CUSTOM_MODE,
    )
    assert beat is not None and beat.base_mode & 128  # still armed, holding


def test_nan_setpoints_are_rejected_never_flown(start_bridge):
    bridge = start_bridge("--quiet")
    api = bridge.api()
    stream_attitude(api, 0.5, 0.6)
    command(api, MAV_CMD_DO_SET_MODE, 1, 6, 0)
    command(api, MAV_CMD_ARM, 1)
    stream_attitude(api, 1.0, 0.6)
    api.mav.set_attitude_target_send(0, 1, 1, 0b111, [math.nan, 0, 0, 0], 0, 0, 0, 0.6)
    api.mav.set_attitude_target_send(0, 1, 1, 0b111, attitude_q(), 0, 0, 0, math.nan)
    refused = stream_until(api, "STATUSTEXT", 10.0, lambda m: "not finite" in m.text, 0.6)
    assert refused is not None
    stream_attitude(api, 0.5, 0.6)
    att = stream_until(api, "ATTITUDE", 5.0, lambda m: True, 0.6)
    assert all(math.isfinite(v) for v in (att.roll, att.pitch, att.yaw))
    assert abs(att.roll) < 0.05 and abs(att.pitch) < 0.05
    beat = stream_until(api, "HEARTBEAT", 5.0, lambda m: m.get_srcComponent() == 1, 0.6)
    assert beat.custom_mode == OFFBOARD_CUSTOM_MODE


def test_takeoff_land_and_kill(start_bridge):
    bridge = start_bridge("--quiet")

    async def flight() -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

        async with mavsdk_system(bridge.api_port) as system:
            telemetry, action = TelemetryAsync(system), ActionAsync(system)
            await first(telemetry.subscribe_health(), lambda h: h.is_armable, 30)
            await action.set_takeoff_altitude(2.0)
            assert await action.get_takeoff_altitude() == pytest.approx(2.0)
            await action.arm()
            await action.takeoff()
            await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 1.85, 20)
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 10)
            held = await first(telemetry.subscribe_position(), lambda p: True, 5)
            assert held.relative_altitude_m == pytest.approx(2.0, abs=0.15)
            await action.land()
            await first(
                telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 30
            )
            await first(telemetry.subscribe_armed(), lambda a: not a, 10)  # COM_DISARM_LAND
            await action.arm()
            await action.takeoff()
            await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 1.5, 20)
            await action.kill()
            await first(telemetry.subscribe_armed(), lambda a: not a, 3)
            await first(
                telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 10
            )

    run(flight())


def test_inner_loop_gain_parameter_changes_the_flight(start_bridge):
    bridge = start_bridge("--quiet")

    async def flight() -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        async with mavsdk_system(bridge.api_port) as system:
            telemetry, action = TelemetryAsync(system), ActionAsync(system)
            offboard, param = OffboardAsync(system), ParamAsync(system)
            assert await param.get_param_float("MCPCC_R_HOD_C") == pytest.approx(10.0)
            assert await param.get_param_int("SIM_INNER_LOOP") == 0
            with pytest.raises(ParamError):  # ω_c·dt = 1 breaks forward Euler at 500 Hz
                await param.set_param_float("MCPCC_R_OBS_W", 500.0)
            assert await param.get_param_float("MCPCC_R_OBS_W") == pytest.approx(2.3)
            await first(telemetry.subscribe_health(), lambda h: h.is_armable, 30)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.62))
            await action.arm()
            await offboard.start()
            await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 1.0, 15)

            async def level() -> None:
                await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, HOVER))
                await first(
                    telemetry.subscribe_attitude_euler(), lambda e: abs(e.roll_deg) < 0.5, 10
                )
                await asyncio.sleep(0.5)

            async def roll_rise_time() -> float:
                """1° → 8° of a 10° roll step, on the vehicle's own clock (the
                ATTITUDE timestamps), so link latency and a loaded machine do not count."""
                stream = telemetry.subscribe_attitude_euler()
                await offboard.set_attitude(Attitude(10.0, 0.0, 0.0, 0.56))
                start = await first(stream, lambda e: e.roll_deg > 1.0, 10)
                stream = telemetry.subscribe_attitude_euler()
                end = await first(stream, lambda e: e.roll_deg > 8.0, 10)
                await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6))
                return (end.timestamp_us - start.timestamp_us) * 1e-6

            await level()
            fast = await roll_rise_time()
            await level()
            await param.set_param_float("MCPCC_R_HOD_C", 1.0)
            assert await param.get_param_float("MCPCC_R_HOD_C") == pytest.approx(1.0)
            slow = await roll_rise_time()
            assert slow > 4 * fast and slow > 0.2, (fast, slow)  # sim: 0.05 s vs 0.33 s

    run(flight())


PREARM = 1 << 28


def send_vision(conn, seconds: float, x: float, y: float, odometry_type: int | None = None) -> None:
    nan21 = [math.nan] * 21
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if odometry_type is None:
            conn.mav.vision_position_estimate_send(0, x, y, 0.0, 0.0, 0.0, 0.0, nan21, 0)
        else:
            conn.mav.odometry_send(
                0, 1, 12, x, y, 0.0, [1.0, 0, 0, 0], 0, 0, 0, 0, 0, 0, nan21, nan21, 0,
                odometry_type, 100,
            )  # fmt: skip
        time.sleep(0.02)


def test_external_vision_is_the_position_estimate_when_enabled(start_bridge):
    bridge = start_bridge("--quiet", "--param", "EKF2_EV_CTRL=3")
    api = bridge.api()
    status = recv(api, "SYS_STATUS", 5.0)
    assert not status.onboard_control_sensors_health & PREARM  # no vision yet
    assert command(api, MAV_CMD_ARM, 1).result != ACCEPTED
    assert recv(api, "STATUSTEXT", 5.0, lambda m: "no valid local position" in m.text)
    near = lambda x, y: lambda m: abs(m.x - x) < 0.05 and abs(m.y - y) < 0.05
    send_vision(api, 1.0, 1.0, -2.0, odometry_type=6)  # MOCAP-typed: PX4 does not fuse it
    # what the vehicle sent meanwhile is queued: none of it used the odometry
    assert recv(api, "LOCAL_POSITION_NED", 1.0, near(1.0, -2.0)) is None
    assert recv(api, "SYS_STATUS", 1.0, lambda m: m.onboard_control_sensors_health & PREARM) is None
    send_vision(api, 1.0, 1.0, -2.0)  # VISION_POSITION_ESTIMATE
    assert recv(api, "LOCAL_POSITION_NED", 3.0, near(1.0, -2.0)) is not None
    assert recv(api, "SYS_STATUS", 3.0, lambda m: m.onboard_control_sensors_health & PREARM)
    send_vision(api, 1.0, 3.0, 0.5, odometry_type=2)  # VISION-typed ODOMETRY
    assert recv(api, "LOCAL_POSITION_NED", 3.0, near(3.0, 0.5)) is not None
    stale = recv(api, "SYS_STATUS", 5.0, lambda m: not m.onboard_control_sensors_health & PREARM)
    assert stale is not None  # vision stopped: the estimate is invalid again


def test_a_vision_position_no_lab_has_is_refused_and_the_vehicle_stays_up(start_bridge):
    """x = 1e9 used to reach GLOBAL_POSITION_INT's int32 fields and end the process."""
    bridge = start_bridge("--quiet", "--param", "EKF2_EV_CTRL=3")
    api = bridge.api()
    send_vision(api, 1.0, 1.0, 1.0)
    recv(api, "HEARTBEAT", 0.5, lambda m: False)  # drain what queued meanwhile
    api.mav.vision_position_estimate_send(0, 1.0e9, 1.0, 0.0, 0.0, 0.0, 0.0, [math.nan] * 21, 0)
    text = recv(api, "STATUSTEXT", 5.0, lambda m: "position out of range" in m.text)
    assert text is not None and text.text.startswith("VISION_POSITION_ESTIMATE")
    send_vision(api, 0.5, 2.0, 1.0)
    local = recv(api, "LOCAL_POSITION_NED", 3.0, lambda m: abs(m.x - 2.0) < 0.05)
    assert local is not None and bridge.alive()
    assert recv(api, "GLOBAL_POSITION_INT", 3.0) is not None


def test_timesync_is_answered_as_px4_does(start_bridge):
    api = start_bridge("--quiet").api()
    api.mav.timesync_send(0, 123456789)
    reply = recv(api, "TIMESYNC", 5.0, lambda m: m.ts1 == 123456789 and m.tc1 != 0)
    assert reply is not None


def test_speed_factor_scales_sim_time_but_not_heartbeats(start_bridge):
    bridge = start_bridge("--quiet", "--speed", "4")
    gcs = bridge.gcs()
    first_att = recv(gcs, "ATTITUDE", 5.0)
    began = time.monotonic()
    beats = 0
    while time.monotonic() - began < 3.0:
        if recv(gcs, "HEARTBEAT", 0.3, lambda m: m.get_srcComponent() == 1) is not None:
            beats += 1
    last_att = recv(gcs, "ATTITUDE", 5.0)
    wall = time.monotonic() - began
    sim = (last_att.time_boot_ms - first_att.time_boot_ms) / 1000
    assert sim / wall == pytest.approx(4.0, rel=0.25)
    assert 2 <= beats <= 4  # 1 Hz wall clock


def test_each_attitude_setpoint_is_receipted_with_when_it_arrived(start_bridge):
    """--setpoint-receipts: one datagram per SET_ATTITUDE_TARGET that is a proof of life,
    carrying what arrived and when (CLOCK_MONOTONIC, between our send and our receive)."""
    import socket

    from labspec import receipts

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
        port = sock.getsockname()[1]
        bridge = start_bridge("--quiet", "--setpoint-receipts", f"127.0.0.1:{port}")
        api = bridge.api()
        assert recv(api, "HEARTBEAT", 60.0) is not None
        q = [0.9987502, 0.0499792, 0.0, 0.0]  # 5.7° of roll
        got = []
        for thrust in (0.41, 0.42, 0.43):
            sent = time.monotonic()
            api.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0, 0, 0, thrust)
            receipt = receipts.decode(sock.recv(64))
            assert receipt is not None
            got.append((sent, receipt, time.monotonic()))
        api.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0, 0, 0, math.nan)  # refused
        with pytest.raises(TimeoutError):
            sock.recv(64)
    for (sent, receipt, back), thrust in zip(got, (0.41, 0.42, 0.43), strict=True):
        assert sent < receipt.received < back
        assert receipt.thrust == pytest.approx(thrust, abs=1e-7)
        assert receipt.quaternion == pytest.approx(q, abs=1e-7)


def test_sim_bridge_runs_above_other_programs_as_a_vehicles_own_processor(start_bridge):
    bridge = start_bridge("--quiet", "--mocap", "natnet://127.0.0.1:0")
    bridge.gcs()  # its heartbeat: the NatNet thread has started too
    if may_raise_priority(VEHICLE_NICENESS):
        assert niceness(bridge.process.pid) == {VEHICLE_NICENESS}
    else:
        assert f"not {VEHICLE_NICENESS}: raising it needs root, CAP_SYS_NICE" in bridge.output()
    chosen = start_bridge("--quiet", "--nice", "5")
    chosen.gcs()
    assert niceness(chosen.process.pid) == {5}


def test_a_refused_priority_is_said_and_the_vehicle_runs_at_its_own():
    """Without CAP_SYS_NICE (dropped by setpriv when the tests run as root) or a nice limit."""
    drop = DROP_SYS_NICE if may_raise_priority(VEHICLE_NICENESS) else []
    command = [*drop, sys.executable, "-m", "sim_bridge.cli", "--duration", "0.5", "--quiet",
               "--mocap", "none", "--gcs", "none", "--mavlink", "udpout:127.0.0.1:9"]  # fmt: skip
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=120, preexec_fn=no_nice_limit
    )
    own = os.getpriority(os.PRIO_PROCESS, 0)
    assert done.returncode == 0, done.stderr
    assert f"runs at niceness {own}, not {VEHICLE_NICENESS}" in done.stderr
    assert "stopped at t = 0.5 s" in done.stderr
