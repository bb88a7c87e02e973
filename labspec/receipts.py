"""Receipts: in loopback, sim-bridge tells whoever listens when each attitude setpoint
and each command reached it, so a flight's log can show the whole path mocap → setpoint
→ vehicle on one clock (CLOCK_MONOTONIC is the same for every process on a machine), and
a test can see what reached the vehicle, and from whom, after a given moment.

One UDP datagram per SET_ATTITUDE_TARGET received: ``MAGIC``, then the receive time
(s, CLOCK_MONOTONIC) and what arrived (quaternion w, x, y, z and thrust, as float32 on
the wire); one per COMMAND_LONG or COMMAND_INT: ``COMMAND_MAGIC``, the receive time, the
command's id, its sender's system and component, and its first two parameters. PX4 has
no such message; a real vehicle sends none, and the log says NaN.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

MAGIC = b"GCRX"
LAYOUT = struct.Struct("<4sd5f")
COMMAND_MAGIC = b"GCCX"
COMMAND_LAYOUT = struct.Struct("<4sdHBB2f")


@dataclass(frozen=True)
class Receipt:
    received: float
    """s, CLOCK_MONOTONIC, when the vehicle read the setpoint off its socket."""
    quaternion: tuple[float, float, float, float]
    thrust: float


def encode(received: float, quaternion: tuple[float, ...], thrust: float) -> bytes:
    w, x, y, z = (float(v) for v in quaternion)
    return LAYOUT.pack(MAGIC, received, w, x, y, z, float(thrust))


def decode(datagram: bytes) -> Receipt | None:
    """The receipt, or None for anything else (wrong size, magic or a non-finite value)."""
    if len(datagram) != LAYOUT.size:
        return None
    magic, received, w, x, y, z, thrust = LAYOUT.unpack(datagram)
    values = (received, w, x, y, z, thrust)
    if magic != MAGIC or not all(math.isfinite(v) for v in values):
        return None
    return Receipt(received, (w, x, y, z), thrust)


@dataclass(frozen=True)
class CommandReceipt:
    received: float
    """s, CLOCK_MONOTONIC, when the vehicle read the command off its socket."""
    command: int
    """MAV_CMD id."""
    source_system: int
    source_component: int
    params: tuple[float, float]
    """Its param1 and param2 (DO_SET_MODE: base mode, main mode; ARM_DISARM: arm, force)."""


def encode_command(
    received: float, command: int, source: tuple[int, int], params: tuple[float, float]
) -> bytes:
    p1, p2 = (v if math.isfinite(v) else 0.0 for v in params)
    return COMMAND_LAYOUT.pack(COMMAND_MAGIC, received, command & 0xFFFF, source[0] & 0xFF,
                               source[1] & 0xFF, p1, p2)  # fmt: skip


def decode_command(datagram: bytes) -> CommandReceipt | None:
    """The command receipt, or None for anything else."""
    if len(datagram) != COMMAND_LAYOUT.size:
        return None
    magic, received, command, system, component, p1, p2 = COMMAND_LAYOUT.unpack(datagram)
    if magic != COMMAND_MAGIC or not math.isfinite(received):
        return None
    return CommandReceipt(received, command, system, component, (p1, p2))
