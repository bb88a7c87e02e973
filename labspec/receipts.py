"""Setpoint receipts: in loopback, sim-bridge tells groundctl when each attitude
setpoint reached it, so a flight's log can show the whole path mocap → setpoint →
vehicle on one clock (CLOCK_MONOTONIC is the same for every process on a machine).

One UDP datagram per SET_ATTITUDE_TARGET received: ``MAGIC``, then the receive time
(s, CLOCK_MONOTONIC) and what arrived (quaternion w, x, y, z and thrust, as float32 on
the wire). PX4 has no such message; a real vehicle sends none, and the log says NaN.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

MAGIC = b"GCRX"
LAYOUT = struct.Struct("<4sd5f")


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
