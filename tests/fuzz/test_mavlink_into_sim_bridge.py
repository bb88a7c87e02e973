"""MAVLink into sim-bridge: the extreme values of every field of every message it handles
(and of every parameter and command), then hostile random frames up to FUZZ_DATAGRAMS.
It must stay up and answering, count every refusal, keep its memory flat and its
STATUSTEXT within PX4-like limits."""

from __future__ import annotations

import itertools
import math
import random
import re
import signal
import socket
import time
from collections import Counter
from collections.abc import Iterator
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from labspec.px4_params import PX4_PARAMS
from labspec.ranges import obeys
from sim_bridge.mavlink.vehicle import STATUSTEXT_BURST, STATUSTEXT_RATE, PX4Vehicle
from tests.e2e.conftest import command, recv
from tests.e2e.test_fuzz import frames
from tests.fuzz.conftest import DATAGRAMS, FIGURES, rss_mb

FLOAT32_MAX = 3.4028234e38
EXTREME_FLOATS = [math.nan, math.inf, -math.inf, FLOAT32_MAX, -FLOAT32_MAX, 1e9, -1e9, 1e-45, 0.0]
EXTREME_DOUBLES = [math.nan, math.inf, -math.inf, 1.7e308, -1.7e308, 0.0]


def extreme_values(kind: str, length: int) -> list[Any]:
    if kind == "float":
        return EXTREME_FLOATS
    if kind == "double":
        return EXTREME_DOUBLES
    if kind == "char":
        return [b"", b"\xff" * max(length, 1), b"A" * max(length, 1)]
    bits = int(re.sub(r"\D", "", kind) or 8)
    if kind.startswith("u"):
        return [0, 1, 2**bits - 1]
    return [-(2 ** (bits - 1)), -1, 0, 2 ** (bits - 1) - 1]


def fields_of(cls: type) -> list[tuple[str, str, int]]:
    """(name, type, array length or 0) in constructor order (pymavlink keeps the array
    lengths in wire order)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [(n, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]


def base_fields(cls: type) -> dict[str, Any]:
    """A plausible message: zeros, aimed at the vehicle, unit quaternions."""
    values: dict[str, Any] = {}
    for name, kind, length in fields_of(cls):
        zero: Any = b"" if kind == "char" else 0.0 if kind in ("float", "double") else 0
        values[name] = [zero] * length if length and kind != "char" else zero
    for name in ("target_system", "target_component"):
        if name in values:
            values[name] = 1
    if "q" in values:
        values["q"] = [1.0, 0.0, 0.0, 0.0]
    return values


def extreme_messages() -> Iterator[tuple[Any, str | None]]:
    """Every handled message with one field at a time at each extreme of its type; every
    command with one parameter at a time at each float extreme; every parameter set to
    each float extreme. Yields (message, the field it varies)."""
    handled = [cls for cls in mavlink.mavlink_map.values() if cls.msgname in PX4Vehicle._HANDLERS]
    for cls in handled:
        for name, kind, length in fields_of(cls):
            for value in extreme_values(kind, length):
                fields = base_fields(cls)
                fields[name] = [value] * length if length and kind != "char" else value
                yield cls(*(fields[n] for n in cls.fieldnames)), name
    for cmd in PX4Vehicle._COMMANDS:
        for index in range(1, 8):
            for value in EXTREME_FLOATS:
                params = [0.0] * 7
                params[index - 1] = value
                yield mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *params), None
    for spec in PX4_PARAMS:
        for value in EXTREME_FLOATS:
            yield mavlink.MAVLink_param_set_message(1, 1, spec.name.encode(), value, 9), None


def expected_vision_refusals() -> int:
    """VISION_POSITION_ESTIMATEs among the extremes that labspec.ranges refuses."""
    count = 0
    for msg, field in extreme_messages():
        if msg.get_type() != "VISION_POSITION_ESTIMATE":
            continue
        value = getattr(msg, field)
        quantity = {"x": "position", "y": "position", "z": "position",
                    "roll": "angle", "pitch": "angle", "yaw": "angle"}.get(field)  # fmt: skip
        if quantity is not None and not obeys(quantity, value):
            count += 1
    return count


def hostile_frames(count: int) -> list[bytes]:
    """Random frames (noise, flipped, truncated, hostile content), but none that decodes
    to a VISION_POSITION_ESTIMATE: those are counted exactly from the extremes alone."""
    rng = random.Random(2026)
    out: list[bytes] = []
    while len(out) < count:
        for frame in frames(rng, count - len(out)):
            parser = mavlink.MAVLink(None)  # one per datagram, as sim-bridge parses them
            parser.robust_parsing = True
            try:
                decoded = parser.parse_buffer(frame) or []
            except Exception:
                decoded = []
            if not any(m.get_type() == "VISION_POSITION_ESTIMATE" for m in decoded):
                out.append(frame)
    return out


def refusals(summary: str) -> dict[str, int]:
    """``reason ×count`` pairs from sim-bridge's last line."""
    listed = summary.partition("refused: ")[2]
    pairs = (item.rpartition(" ×") for item in listed.split(", ") if " ×" in item)
    return {reason: int(n) for reason, _, n in pairs}


def test_extreme_and_hostile_mavlink_does_not_end_sim_bridge(start_bridge: Any) -> None:
    bridge = start_bridge("--quiet", "--param", "EKF2_EV_CTRL=3")
    gcs = bridge.gcs()
    # room for the vehicle's reply bursts (a PARAM_VALUE per PARAM_SET): what the
    # vehicle sent is measured, not what a full socket buffer let through
    gcs.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    target = next(iter(gcs.clients))
    mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=1)
    datagrams = [msg.pack(mav) for msg, _ in extreme_messages()]
    extremes = len(datagrams)
    datagrams += hostile_frames(max(0, DATAGRAMS - extremes))
    statustext: Counter[int] = Counter()
    heartbeats: list[float] = []

    def drain() -> None:
        while (msg := gcs.recv_match(blocking=False)) is not None:
            now = time.monotonic()
            if msg.get_type() == "STATUSTEXT":
                statustext[int(now)] += 1
            elif msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                heartbeats.append(now)

    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    started = time.monotonic()
    rss_before = None
    try:
        for k, datagram in enumerate(datagrams):
            sender.sendto(datagram, target)
            if k % 100 == 0:
                time.sleep(0.004)  # about 25,000 datagrams a second: the vehicle keeps up
                drain()
            if k == min(2000, len(datagrams) // 10):
                rss_before = rss_mb(bridge.process.pid)
        time.sleep(1.0)
        drain()
    finally:
        sender.close()
    elapsed = time.monotonic() - started
    assert bridge.alive(), bridge.output()[-3000:]
    rss_after = rss_mb(bridge.process.pid)
    # still answering: a parameter, a command, finite telemetry
    gcs.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    value = recv(gcs, "PARAM_VALUE", 5.0, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert value is not None and math.isfinite(value.param_value)
    ack = command(gcs, 512, 148)
    assert ack is not None and ack.result == 0
    attitude = recv(gcs, "ATTITUDE", 5.0)
    assert all(math.isfinite(v) for v in (attitude.roll, attitude.pitch, attitude.yaw))
    bridge.process.send_signal(signal.SIGINT)
    bridge.process.wait(15)
    summary = bridge.output().strip().splitlines()[-1]
    refused = refusals(summary)
    vision = sum(n for reason, n in refused.items() if reason.startswith("VISION_POSITION"))
    assert vision == expected_vision_refusals(), summary
    worst_second = max(statustext.values(), default=0)
    assert worst_second <= STATUSTEXT_BURST + STATUSTEXT_RATE, statustext
    gaps = [b - a for a, b in itertools.pairwise(heartbeats)]
    # As received here, sharing two cores with the sender and the vehicle, the gap reaches
    # about 2 s under this flood (not yet explained: handling checks the heartbeat after
    # every message); below the 3 s after which MAVSDK and QGC call the link lost.
    assert max(gaps, default=0.0) < 2.5
    assert rss_before is not None and abs(rss_after - rss_before) <= 5.0
    malformed = int(re.search(r"(\d+) malformed", summary.split("gcs:")[-1]).group(1))
    FIGURES.append(
        f"MAVLink into sim-bridge: {len(datagrams):,} datagrams ({extremes:,} extreme-value "
        f"messages) in {elapsed:.0f} s: 0 crashes; {malformed:,} malformed and "
        f"{sum(refused.values()):,} refused, counted ({len(refused)} reasons; every one of "
        f"the {vision} out-of-range VISION_POSITION_ESTIMATEs); RSS {rss_before:.1f} → "
        f"{rss_after:.1f} MB; STATUSTEXT at most {worst_second}/s "
        f"({sum(statustext.values())} in all); heartbeat gap ≤ {max(gaps, default=0):.2f} s"
    )
