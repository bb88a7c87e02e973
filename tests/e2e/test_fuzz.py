"""Garbage on the wire: sim-bridge drops what it cannot use and keeps flying and answering."""

from __future__ import annotations

import math
import random
import socket
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from tests.e2e.conftest import command, recv

pytestmark = pytest.mark.timeout(600)

FRAMES = 12_000


def random_value(kind: str, rng: random.Random) -> object:
    if kind == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randrange(20)))
    if kind in ("float", "double"):
        return rng.choice([math.nan, math.inf, -math.inf, 0.0, 1e30, -1e30, rng.uniform(-2, 2)])
    bits = {"int8_t": 8, "uint8_t": 8, "int16_t": 16, "uint16_t": 16, "int32_t": 32}.get(kind, 32)
    if kind.startswith("u"):
        return rng.randrange(2**bits) if kind != "uint64_t" else rng.randrange(2**63)
    if kind == "int64_t":
        return rng.randrange(-(2**63), 2**63)
    return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))


def random_message(rng: random.Random) -> mavlink.MAVLink_message:
    """A well-formed frame of a random message type with hostile field values, aimed
    at the vehicle half of the time."""
    cls = rng.choice(list(mavlink.mavlink_map.values()))
    args = []
    for name, kind, length in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths, strict=True):
        if kind == "char":
            args.append(random_value("char", rng)[: length or 1])
        elif length:
            args.append([random_value(kind, rng) for _ in range(length)])
        elif name in ("target_system", "target_component") and rng.random() < 0.5:
            args.append(1)
        else:
            args.append(random_value(kind, rng))
    return cls(*args)


def frames(rng: random.Random, count: int) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=1)
    out: list[bytes] = []
    for i in range(count):
        choice = i % 4
        if choice == 0:  # noise
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
            continue
        try:
            frame = bytearray(random_message(rng).pack(mav))
        except (struct.error, TypeError, ValueError, OverflowError):
            frame = bytearray(b"\xfd\x09")
        if choice == 1:  # flipped bytes: almost always a CRC failure
            for _ in range(rng.randrange(1, 4)):
                frame[rng.randrange(len(frame))] = rng.randrange(256)
        elif choice == 2:  # truncated
            frame = frame[: rng.randrange(1, max(2, len(frame)))]
        out.append(bytes(frame))  # choice 3: valid CRC, hostile content
    return out


def test_ten_thousand_hostile_frames(start_bridge):
    bridge = start_bridge("--quiet")
    gcs = bridge.gcs()
    # The vehicle's GCS socket is whatever port its heartbeats come from.
    assert len(gcs.clients) == 1
    target = next(iter(gcs.clients))
    rng = random.Random(1234)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for k, frame in enumerate(frames(rng, FRAMES)):
            sender.sendto(frame, target)
            if k % 200 == 0:
                time.sleep(0.01)  # let the vehicle's receive buffer drain
                gcs.recv_match(blocking=False)
    finally:
        sender.close()
    time.sleep(1.0)
    assert bridge.alive(), bridge.output()
    # Still answering: heartbeats, a parameter read, a command.
    assert recv(gcs, "HEARTBEAT", 5.0, lambda m: m.get_srcComponent() == 1) is not None
    gcs.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    value = recv(gcs, "PARAM_VALUE", 5.0, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert value is not None and math.isfinite(value.param_value)
    ack = command(gcs, 512, 148)  # REQUEST_MESSAGE AUTOPILOT_VERSION
    assert ack is not None and ack.result == 0
    status = recv(gcs, "SYS_STATUS", 5.0)
    assert status.errors_comm > 100  # the malformed frames were counted
    attitude = recv(gcs, "ATTITUDE", 5.0)
    assert all(math.isfinite(v) for v in (attitude.roll, attitude.pitch, attitude.yaw))
