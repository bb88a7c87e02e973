"""MAVLink into groundctl: a fake autopilot that sends, through MAVSDK, the extreme values
of every field of the telemetry groundctl reads (position and velocity, attitude,
heartbeat and mode, armed and landed state, battery, health, STATUSTEXT). groundctl's
link must neither fail nor hand a non-finite or out-of-range position or attitude to the
controller, and must count what it refused."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundctl.link.vehicle import TelemetryPoseSource, VehicleLink
from groundctl.runtime.session import connect
from labspec.ranges import obeys
from tests.e2e.conftest import free_udp_port
from tests.fuzz.conftest import FIGURES
from tests.fuzz.test_mavlink_into_sim_bridge import base_fields, extreme_values, fields_of

TELEMETRY = [
    "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ATTITUDE", "HEARTBEAT", "EXTENDED_SYS_STATE",
    "SYS_STATUS", "BATTERY_STATUS", "STATUSTEXT", "GLOBAL_POSITION_INT", "ALTITUDE",
    "HOME_POSITION", "GPS_RAW_INT", "ODOMETRY",
]  # fmt: skip


def telemetry_extremes() -> list[Any]:
    out = []
    for cls in mavlink.mavlink_map.values():
        if cls.msgname not in TELEMETRY:
            continue
        for name, kind, length in fields_of(cls):
            for value in extreme_values(kind, length):
                fields = base_fields(cls)
                fields[name] = [value] * length if length and kind != "char" else value
                out.append(cls(*(fields[n] for n in cls.fieldnames)))
    return out


def test_extreme_telemetry_never_reaches_the_controller() -> None:
    port = free_udp_port()
    stop = threading.Event()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    extremes = [m.pack(mav) for m in telemetry_extremes()]
    sent = {"extremes": 0}

    def autopilot() -> None:
        """A PX4-looking heartbeat and a good pose 50 times a second, the extremes between."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        heartbeat = mavlink.MAVLink_heartbeat_message(2, 12, 128 | 1, 0, 4, 3)
        k = 0
        while not stop.is_set():
            frames = [heartbeat.pack(mav)] if k % 10 == 0 else []
            frames.append(
                mavlink.MAVLink_local_position_ned_message(k, 1.0, 2.0, -1.0, 0, 0, 0).pack(mav)
            )
            frames.append(
                mavlink.MAVLink_attitude_quaternion_message(
                    k, 1.0, 0.0, 0.0, 0.0, 0, 0, 0, [0.0] * 4
                ).pack(mav)
            )
            if k > 100:  # connected by now: the extremes, 20 per cycle
                for _ in range(20):
                    frames.append(extremes[sent["extremes"] % len(extremes)])
                    sent["extremes"] += 1
            for frame in frames:
                sock.sendto(frame, ("127.0.0.1", port))
            k += 1
            time.sleep(0.02)
        sock.close()

    thread = threading.Thread(target=autopilot, daemon=True)
    thread.start()
    events: list[str] = []
    looks = {"n": 0, "bad": 0}

    async def watch() -> tuple[int, int]:
        async with connect(f"udpin://127.0.0.1:{port}", 30.0) as system:
            link = VehicleLink(system, events.append)
            link.start()
            pose = TelemetryPoseSource(link)
            await pose.start(timeout=10.0)
            deadline = time.monotonic() + 60.0
            while sent["extremes"] < 2 * len(extremes) and time.monotonic() < deadline:
                sample = pose.latest()
                attitude = link.snapshot().attitude
                looks["n"] += 1
                if sample is not None and sample.valid:
                    good = obeys("position", sample.position) and obeys("velocity", sample.velocity)
                    looks["bad"] += not good
                if not obeys("quaternion norm", float(np.linalg.norm(attitude))):
                    looks["bad"] += 1
                await asyncio.sleep(0.005)
            link.stop()
            return link.refused, link.snapshot().messages

    try:
        refused, messages = asyncio.run(watch())
    finally:
        stop.set()
        thread.join(2.0)
    failures = [e for e in events if "callback failed" in e]
    assert looks["bad"] == 0
    assert not failures, failures[:5]
    assert refused > 0 and sent["extremes"] >= 2 * len(extremes)
    FIGURES.append(
        f"MAVLink telemetry into groundctl (through MAVSDK): {len(extremes):,} extreme-value "
        f"messages sent twice each among {messages:,} telemetry updates: no bad position or "
        f"attitude seen by the controller in {looks['n']:,} looks, {refused} refused and "
        "counted, no callback failed"
    )
