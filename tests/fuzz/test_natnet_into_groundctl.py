"""NatNet into groundctl's client: frames with every field at its extremes, garbage, and
replies nobody asked for, FUZZ_DATAGRAMS in all, while the real server streams. The
client must never hand out a non-finite or out-of-range pose, count what it refuses,
keep its memory flat, and still read the good frames."""

from __future__ import annotations

import asyncio
import math
import random
import socket
import struct
import time
from collections.abc import Iterator

import numpy as np

from groundctl.mocap.natnet_client import NatNetSource
from labspec import natnet
from labspec.ranges import obeys
from tests.fuzz.conftest import DATAGRAMS, FIGURES, rss_mb
from tests.mocap.test_natnet import POSE, serve

FLOAT32_MAX = 3.4028234e38
FLOATS = [math.nan, math.inf, -math.inf, FLOAT32_MAX, -FLOAT32_MAX, 1e9, -1e9, 0.0, 1e-45]
INT32 = [-(2**31), -1, 0, 2**31 - 1]
UINT64 = [0, 2**64 - 1]


def extreme_frames(body_id: int) -> Iterator[tuple[natnet.Frame, bool]]:
    """One field at a time at each extreme of its type, for the tracked body: (frame,
    whether labspec.ranges refuses its pose — decoded, tracked and finite, but out of
    range)."""
    position, quaternion = (0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)

    def frame(pos=position, quat=quaternion, number=1, stamp=1.0, mid=0, rx=0, tx=0, bid=body_id):
        body = natnet.RigidBodyPose(bid, pos, quat, 0.0, True)
        return natnet.Frame(number, (body,), stamp, mid, rx, tx)

    for axis in range(3):
        for value in FLOATS:
            pos = list(position)
            pos[axis] = value
            finite = math.isfinite(np.float32(value))
            yield frame(pos=tuple(pos)), finite and not obeys("position", np.float32(value))
    for axis in range(4):
        for value in FLOATS:
            quat = list(quaternion)
            quat[axis] = value
            q32 = np.array(quat, dtype=np.float32).astype(np.float64)
            finite = bool(np.all(np.isfinite(q32)))
            yield (
                frame(quat=tuple(quat)),
                finite and not obeys("quaternion norm", np.linalg.norm(q32)),
            )
    for number in INT32:
        yield frame(number=number), False
    for stamp in [1.7e308, -1.7e308, 0.0, 1e-300]:
        yield frame(stamp=stamp), False
    for mid in UINT64:
        for tx in UINT64:
            yield frame(mid=mid, tx=tx), False
    for bid in INT32:
        yield frame(bid=bid), False


def garbage(rng: random.Random, good: bytes) -> bytes:
    kind = rng.randrange(6)
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
    if kind == 1:
        return good[: rng.randrange(1, len(good))]
    if kind == 2:
        return struct.pack("<HH", natnet.NAT_FRAMEOFDATA, 60000) + b"\0" * 20
    if kind == 3:  # a reply nobody asked for
        return struct.pack("<HH", rng.choice([1, 3, 5, 8, 9, 100]), 4) + b"\0\0\0\0"
    if kind == 4:  # a frame claiming absurd counts
        return natnet._header(natnet.NAT_FRAMEOFDATA, struct.pack("<iii", 1, 2**31 - 1, 8))
    broken = bytearray(good)
    broken[rng.randrange(4, len(broken))] = rng.randrange(256)
    return bytes(broken)


def test_extreme_and_hostile_natnet_never_yields_a_bad_pose() -> None:
    server = serve(rate_hz=120.0)
    source = NatNetSource("127.0.0.1", "vehicle", server.options.command_port)
    rng = random.Random(11)
    seen = {"samples": 0, "bad": 0}

    def look() -> None:
        sample = source.latest()
        if sample is not None:
            seen["samples"] += 1
            pose = np.concatenate([sample.position, sample.attitude, sample.velocity])
            if not (np.all(np.isfinite(pose)) and obeys("position", sample.position)):
                seen["bad"] += 1

    async def attack() -> tuple[int, int, int, float, float, int]:
        await source.start()
        await asyncio.sleep(0.3)
        assert source.body_id is not None
        extremes = list(extreme_frames(source.body_id))
        encoded = [natnet.encode_frame(f) for f, _ in extremes]
        # the garbage is cut from a frame of another body, two bytes off ours in its id:
        # one flipped byte cannot make it ours, so the refusals can be counted exactly
        other = natnet.RigidBodyPose(source.body_id ^ 0x00FF00FF, POSE[0], (0, 0, 0, 1), 0, True)
        good = natnet.encode_frame(natnet.Frame(1, (other,), 1.0, 0, 0, 0))
        command_port = source._command.get_extra_info("sockname")[1]
        data = (server.options.group, server.options.data_port)
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        before = source.stats().received
        rss_before = math.nan
        for k in range(DATAGRAMS):
            if k < len(encoded):
                sender.sendto(encoded[k], data)
            elif k % 2:
                sender.sendto(garbage(rng, good), ("127.0.0.1", command_port))  # replies path
            else:
                sender.sendto(garbage(rng, good), data)
            if k % 50 == 0:
                await asyncio.sleep(0.002)
                look()
            if k == min(2000, DATAGRAMS // 10):
                rss_before = rss_mb()
        sender.close()
        await asyncio.sleep(1.0)
        look()
        after = source.stats().received
        rss_after = rss_mb()
        await source.stop()
        expected = sum(refused for _, refused in extremes)
        return before, after, expected, rss_before, rss_after, len(extremes)

    started = time.monotonic()
    try:
        before, after, expected, rss_before, rss_after, extremes = asyncio.run(attack())
    finally:
        server.stop()
    elapsed = time.monotonic() - started
    stats = source.stats()
    latest = source.latest()
    assert seen["bad"] == 0
    assert stats.refused == expected  # every out-of-range pose refused, and counted
    assert stats.malformed > DATAGRAMS // 10  # the garbage was seen and counted
    assert after - before > 100  # good frames kept coming
    assert latest is not None and latest.valid
    np.testing.assert_allclose(latest.position, POSE[0], atol=0.01)
    assert abs(rss_after - rss_before) <= 5.0
    FIGURES.append(
        f"NatNet into groundctl: {DATAGRAMS:,} datagrams ({extremes} extreme-value frames) in "
        f"{elapsed:.0f} s: 0 crashes, 0 bad poses handed out in {seen['samples']:,} looks; "
        f"{stats.malformed:,} malformed and {stats.refused} out-of-range poses refused, "
        f"counted; RSS {rss_before:.1f} → {rss_after:.1f} MB; good frames still read"
    )


def test_replies_nobody_asked_for_are_counted_not_queued() -> None:
    """A server that keeps answering after the handshake (NAT_RESPONSE, message strings,
    unknown ids): the client drops and counts them; nothing grows."""
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    port = server.getsockname()[1]
    count = max(1000, DATAGRAMS // 10)

    def answer_handshake() -> tuple[str, int]:
        client = None
        for _ in range(2):
            request, client = server.recvfrom(65535)
            message, _ = natnet.split(request)
            if message == natnet.NAT_CONNECT:
                server.sendto(natnet.encode_server_info(port, multicast=False), client)
            else:
                server.sendto(natnet.encode_model_definitions([(1, "vehicle")]), client)
        assert client is not None
        return client

    async def run() -> int:
        source = NatNetSource("127.0.0.1", "vehicle", port)
        loop = asyncio.get_running_loop()
        handshake = loop.run_in_executor(None, answer_handshake)
        await source.start(timeout=5.0)
        client = await handshake
        for k in range(count):
            message = (natnet.NAT_RESPONSE, natnet.NAT_MESSAGESTRING, 100, 77)[k % 4]
            server.sendto(struct.pack("<HH", message, 4) + b"\0\0\0\0", client)
            if k % 20 == 0:
                await asyncio.sleep(0.001)
        await asyncio.sleep(0.5)
        await source.stop()
        assert source._replies is None
        return source.replies_dropped

    try:
        dropped = asyncio.run(run())
    finally:
        server.close()
    # every reply that reached the socket was counted (UDP itself may drop a few when
    # the receive buffer is full: never more, never stored)
    assert 0.98 * count <= dropped <= count
    FIGURES.append(
        f"NatNet server answering {count:,} times after the handshake: {dropped:,} replies "
        "counted and dropped, none queued"
    )
