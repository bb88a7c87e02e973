"""NatNet 4.1 on loopback: the wire format, our client against the sim's server, dropouts,
occlusions, and ≥ 10⁴ malformed datagrams that must not stop good frames."""

import asyncio
import math
import random
import socket
import struct
import time

import numpy as np
import pytest

from groundctl.control.rotations import quat_from_euler
from groundctl.mocap.natnet_client import MocapError, NatNetSource
from labspec import natnet
from sim_bridge.mocap.server import MocapOptions, NatNetServer
from tests.e2e.conftest import free_udp_port

POSE = (np.array([1.0, 2.0, -0.5]), quat_from_euler(0.05, -0.1, 0.7))


def test_frame_round_trip_and_validation():
    body = natnet.RigidBodyPose(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.0002, True)
    frame = natnet.Frame(42, (body,), 12.5, 100, 200, 300)
    message, payload = natnet.split(natnet.encode_frame(frame))
    assert message == natnet.NAT_FRAMEOFDATA
    decoded = natnet.decode_frame(payload)
    assert decoded.number == 42 and decoded.bodies[0].position == (1.0, 2.0, 3.0)
    assert decoded.bodies[0].tracking_valid and decoded.transmit == 300
    with pytest.raises(natnet.NatNetError, match="declares"):
        natnet.split(natnet.encode_frame(frame)[:-1])
    with pytest.raises(natnet.NatNetError):
        natnet.decode_frame(payload[:30])
    names = natnet.decode_model_definitions(
        natnet.split(natnet.encode_model_definitions([(1, "cf1"), (7, "x500")]))[1]
    )
    assert names == {1: "cf1", 7: "x500"}
    nan_body = natnet.RigidBodyPose(3, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, True)
    nan_frame = natnet.decode_frame(
        natnet.split(natnet.encode_frame(natnet.Frame(1, (nan_body,), 0, 0, 0, 0)))[1]
    )
    assert not nan_frame.bodies[0].tracking_valid  # NaN is never a tracked pose


def serve(**options) -> NatNetServer:
    server = NatNetServer(
        MocapOptions(command_port=free_udp_port(), data_port=free_udp_port(), **options)
    )
    server.publish(*POSE)
    server.start()
    return server


async def read_for(source: NatNetSource, seconds: float) -> None:
    await source.start()
    try:
        await asyncio.sleep(seconds)
    finally:
        await source.stop()


def test_our_client_reads_the_pose_rate_and_latency():
    server = serve(rate_hz=120.0, position_noise=0.0, attitude_noise_deg=0.0, latency=0.004)
    source = NatNetSource("127.0.0.1", "vehicle", server.options.command_port)

    async def count() -> float:
        await source.start()
        await asyncio.sleep(0.3)
        before, began = source.tracker.received, time.monotonic()
        await asyncio.sleep(3.0)
        rate = (source.tracker.received - before) / (time.monotonic() - began)
        await source.stop()
        return rate

    try:
        rate = asyncio.run(count())
        sample, stats = source.latest(), source.stats()
    finally:
        server.stop()
    assert sample is not None and sample.valid
    np.testing.assert_allclose(sample.position, POSE[0], atol=1e-6)
    np.testing.assert_allclose(sample.attitude, POSE[1], atol=1e-6)
    assert sample.latency == pytest.approx(0.004, abs=1e-5)
    assert rate == pytest.approx(120.0, rel=0.05)  # over 3 s; the 1 s window swings with stalls
    assert stats.malformed == 0 and stats.age < 0.1


def test_unknown_body_and_absent_server_are_clear_errors():
    server = serve()
    try:
        with pytest.raises(MocapError, match=r"no rigid body named 'drone'.*vehicle"):
            asyncio.run(NatNetSource("127.0.0.1", "drone", server.options.command_port).start())
    finally:
        server.stop()
    with pytest.raises(MocapError, match="no NatNet server answered"):
        asyncio.run(NatNetSource("127.0.0.1", "vehicle", free_udp_port()).start(timeout=0.5))


def test_dropouts_and_occlusions_are_counted():
    server = serve(rate_hz=200.0, drop_probability=0.1, occlusions_per_minute=120.0, seed=3)
    source = NatNetSource("127.0.0.1", "vehicle", server.options.command_port)

    async def read_until_the_server_stops() -> None:
        await source.start()
        try:
            await asyncio.sleep(4.0)
            # the server's counts are final once it stops; the client then reads what is
            # still in flight (stopping the client first left frames counted by one side)
            await asyncio.to_thread(server.stop)
            await asyncio.sleep(0.3)
        finally:
            await source.stop()

    try:
        asyncio.run(read_until_the_server_stops())
        stats = source.stats()
        sent = server.stats
    finally:
        server.stop()
    assert sent.occlusions >= 2 and sent.frames_dropped > 20
    # every frame the server skipped is a gap in the numbering the client sees
    assert stats.dropouts == pytest.approx(sent.frames_dropped, abs=3)
    assert stats.lost == pytest.approx(sent.frames_occluded, abs=3)
    assert source.latest().valid  # the last good sample is held through the losses


async def drained(source: NatNetSource, limit: float = 1.0) -> None:
    """Until the source has counted nothing new for 2 ms (at most ``limit`` s)."""
    end = time.monotonic() + limit
    counted = -1
    while time.monotonic() < end:
        stats = source.stats()
        if stats.received + stats.malformed == counted:
            return
        counted = stats.received + stats.malformed
        await asyncio.sleep(0.002)


def test_ten_thousand_malformed_datagrams_do_not_stop_good_frames():
    server = serve(rate_hz=120.0)
    source = NatNetSource("127.0.0.1", "vehicle", server.options.command_port)
    rng = random.Random(7)
    good = natnet.encode_frame(
        natnet.Frame(
            1, (natnet.RigidBodyPose(1, (0.0, 0.0, 0.0), (0, 0, 0, 1), 0, True),), 0, 0, 0, 0
        )
    )

    def garbage() -> bytes:
        kind = rng.randrange(5)
        if kind == 0:
            return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
        if kind == 1:
            return good[: rng.randrange(1, len(good))]  # truncated
        if kind == 2:
            return struct.pack("<HH", natnet.NAT_FRAMEOFDATA, 60000) + b"\0" * 20  # oversized claim
        if kind == 3:
            return struct.pack("<HH", rng.choice([77, 5, 1]), 4) + b"\0\0\0\0"  # wrong id
        broken = bytearray(good)
        broken[rng.randrange(4, len(broken))] = rng.randrange(256)
        return bytes(broken)

    async def attack() -> tuple[int, int]:
        await source.start()
        await asyncio.sleep(0.3)
        before = source.stats().received
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        for k in range(12_000):
            sender.sendto(garbage(), (server.options.group, server.options.data_port))
            if k % 100 == 99:  # the reader runs on this loop: let it empty the socket
                await drained(source)  # first, or the kernel drops what overflows it
        sender.close()
        await asyncio.sleep(1.0)
        after = source.stats().received
        await source.stop()
        return before, after

    try:
        before, after = asyncio.run(attack())
        stats = source.stats()
        latest = source.latest()
    finally:
        server.stop()
    assert stats.malformed > 5000  # most garbage was seen and counted
    assert after - before > 100  # good frames kept coming
    assert latest is not None and latest.valid
    np.testing.assert_allclose(latest.position, POSE[0], atol=0.01)
    assert time.monotonic() - latest.received < 0.5


def test_unicast_frames_reach_a_connected_client():
    server = serve(rate_hz=100.0, multicast=False)
    source = NatNetSource("127.0.0.1", "vehicle", server.options.command_port)
    try:
        asyncio.run(read_for(source, 1.5))
    finally:
        server.stop()
    assert source.info is not None and not source.info.multicast
    assert source.stats().received > 100 and source.latest().valid


def test_velocity_from_the_pose_stream_and_its_stated_delay():
    from groundctl.mocap.source import PoseTracker

    tracker = PoseTracker("vehicle", velocity_cutoff_hz=20.0)
    dt, speed = 1 / 120, np.array([1.0, -0.5, 0.2])
    for k in range(600):
        tracker.add(speed * k * dt, np.array([1.0, 0, 0, 0]), True, received=k * dt, frame=k)
    np.testing.assert_allclose(tracker.latest_good.velocity, speed, rtol=1e-6)
    delay = tracker.velocity.delay(dt)
    assert delay == pytest.approx(dt / 2 + 1 / (2 * math.pi * 20.0))
    # a step in speed: after the stated delay the estimate is ~63 % of the way there
    for k in range(600, 601 + round(delay / dt)):
        tracker.add(
            speed * 600 * dt + 2 * speed * (k - 600) * dt,
            np.array([1.0, 0, 0, 0]),
            True,
            received=k * dt,
        )
    ratio = tracker.latest_good.velocity[0]
    assert 1.4 < ratio < 1.8


def test_mocap_urls_choose_the_backend():
    from groundctl.control.types import ConfigError
    from groundctl.mocap.libmocap import MotionCaptureSource
    from groundctl.mocap.open import open_source

    assert isinstance(open_source("natnet://127.0.0.1:1600"), NatNetSource)
    vicon = open_source("vicon://10.0.0.5", body="cf1")
    assert isinstance(vicon, MotionCaptureSource) and vicon.port == 801
    assert vicon.convention.name == "z-up-enu"
    with pytest.raises(ConfigError, match="use natnet://HOST"):
        open_source("udp://127.0.0.1")
    with pytest.raises(ValueError, match="name the rigid body"):
        open_source("optitrack://127.0.0.1")
