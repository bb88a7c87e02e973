"""Mocap on the wire: sim-bridge emits NatNet; libmotioncapture and our client read it at
once; groundctl forwards it to the vehicle, whose local position then follows it."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest

from groundctl.control.rotations import euler_from_quat
from groundctl.mocap.libmocap import MotionCaptureSource
from groundctl.mocap.natnet_client import NatNetSource
from labspec.frames import FrameConvention
from tests.e2e.conftest import first, free_udp_port, mavsdk_system, run

pytestmark = pytest.mark.timeout(600)


def mocap_args(rate: float, command_port: int, *extra: str) -> list[str]:
    return [
        "--quiet", "--mocap", f"natnet://127.0.0.1:{command_port}", "--mocap-rate", str(rate),
        "--start", "1,2,0", *extra,
    ]  # fmt: skip


def test_motioncapture_and_our_client_read_the_same_stream(start_bridge):
    command = free_udp_port()
    bridge = start_bridge(*mocap_args(120.0, command, "--mocap-data-port", "1511"))

    latencies: list[float] = []

    async def read() -> tuple[NatNetSource, MotionCaptureSource, float]:
        ours = NatNetSource("127.0.0.1", "vehicle", command)
        await ours.start(timeout=60)  # the first sim-bridge on a machine compiles first
        lib = MotionCaptureSource("optitrack", "127.0.0.1", "vehicle", command)
        await lib.start(timeout=10)
        await asyncio.sleep(0.5)
        ours.tracker.listeners.append(lambda sample: latencies.append(sample.latency))
        counts = (ours.tracker.received, lib.tracker.received)
        began = time.monotonic()
        await asyncio.sleep(5.0)
        elapsed = time.monotonic() - began
        rates = (
            (ours.tracker.received - counts[0]) / elapsed,
            (lib.tracker.received - counts[1]) / elapsed,
        )
        await ours.stop()
        await lib.stop()
        return ours, lib, rates

    ours, lib, (our_rate, lib_rate) = run(read())
    assert bridge.alive()
    assert ours.names == {1: "vehicle"}
    for source in (ours, lib):
        sample = source.latest()
        assert sample is not None and sample.valid
        np.testing.assert_allclose(sample.position, [1.0, 2.0, 0.0], atol=0.003)
        roll, pitch, yaw = euler_from_quat(sample.attitude)
        assert max(abs(roll), abs(pitch), abs(yaw)) < math.radians(0.5)
    assert our_rate == pytest.approx(120.0, rel=0.05)
    assert lib_rate == pytest.approx(120.0, rel=0.05)
    # NatNet's own fields: the configured 5 ms plus the age of the newest simulated pose
    # (the vehicle publishes every 2 ms), more only while it catches up after a stall
    assert min(latencies) >= 0.005 - 1e-6
    assert 0.005 <= float(np.median(latencies)) < 0.005 + 0.0025


def test_forwarded_mocap_is_the_vehicles_position_when_vision_is_enabled(start_bridge):
    command = free_udp_port()
    data = str(free_udp_port())
    bridge = start_bridge(
        *mocap_args(120.0, command, "--mocap-data-port", data, "--param", "EKF2_EV_CTRL=3")
    )

    async def flight() -> None:
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        from groundctl.link.vision import VisionForwarder

        # A ground-side yaw offset of 90° makes the forwarded pose differ from the
        # vehicle's truth (1, 2, 0): what the vehicle reports must be the mocap's.
        source = NatNetSource(
            "127.0.0.1", "vehicle", command, FrameConvention("motive-y-up", math.pi / 2)
        )
        await source.start(timeout=60)
        async with mavsdk_system(bridge.api_port) as system:
            telemetry = TelemetryAsync(system)
            health = await first(telemetry.subscribe_health(), lambda h: True, 30)
            assert not health.is_armable  # vision required and absent
            forwarder = VisionForwarder(system, source, rate_hz=50.0)
            forwarder.start()
            await first(telemetry.subscribe_health(), lambda h: h.is_armable, 30)
            pv = await first(
                telemetry.subscribe_position_velocity_ned(),
                lambda p: (
                    abs(p.position.north_m + 2.0) < 0.05 and abs(p.position.east_m - 1.0) < 0.05
                ),
                15,
            )
            assert abs(pv.position.down_m) < 0.05
            await asyncio.sleep(1.0)
            assert forwarder.stats.sent > 40  # latency is measured by examples/mocap_latency.py
            await forwarder.stop()
            await first(telemetry.subscribe_health(), lambda h: not h.is_armable, 10)
        await source.stop()

    run(flight())
