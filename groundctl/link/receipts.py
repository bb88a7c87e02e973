"""Setpoint receipts from sim-bridge in loopback (:mod:`labspec.receipts`): when did the
setpoint just handed to MAVSDK reach the vehicle?

The flight loop says what it sent (:meth:`ReceiptListener.expect`); the first receipt
that carries it completes the tick's log row. MAVSDK re-sends the last setpoint at
20 Hz, so a receipt can repeat an older setpoint: only one carrying the expected
content counts.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

from groundctl.control.rotations import quat_from_euler
from labspec import receipts

QUATERNION_TOLERANCE = 1e-5
"""float32 on the wire and MAVSDK's own Euler → quaternion: equal to ~1e-7."""
THRUST_TOLERANCE = 1e-6


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, listener: ReceiptListener) -> None:
        self.listener = listener

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.listener.on_datagram(data)


class ReceiptListener:
    """Receipts on a loopback UDP port."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.host, self.port = host, port
        self.transport: asyncio.DatagramTransport | None = None
        self.expected: tuple[tuple[float, float, float, float], float] | None = None
        self.on_match: Callable[[float], None] | None = None
        self.matched = 0
        self.other = 0
        """Receipts of a setpoint nobody waits for (MAVSDK's re-sends)."""
        self.malformed = 0

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(
            lambda: _Datagrams(self), local_addr=(self.host, self.port)
        )

    def expect(
        self,
        roll: float,
        pitch: float,
        yaw: float,
        thrust: float,
        on_match: Callable[[float], None],
    ) -> None:
        """The setpoint just sent; ``on_match(received)`` when its receipt comes."""
        q = quat_from_euler(roll, pitch, yaw)
        if q[0] < 0:
            q = -q
        self.expected = ((float(q[0]), float(q[1]), float(q[2]), float(q[3])), float(thrust))
        self.on_match = on_match

    def forget(self) -> None:
        self.expected = self.on_match = None

    def on_datagram(self, data: bytes) -> None:
        receipt = receipts.decode(data)
        if receipt is None:
            if receipts.decode_command(data) is not None:
                self.other += 1  # a command's receipt: the flight's log has the answer
            else:
                self.malformed += 1
            return
        if self.expected is None or self.on_match is None:
            self.other += 1
            return
        (w, x, y, z), thrust = self.expected
        q = receipt.quaternion
        sign = 1.0 if q[0] >= 0 else -1.0
        close = all(
            abs(sign * got - want) <= QUATERNION_TOLERANCE
            for got, want in zip(q, (w, x, y, z), strict=True)
        )
        if not (close and math.isclose(receipt.thrust, thrust, abs_tol=THRUST_TOLERANCE)):
            self.other += 1
            return
        on_match = self.on_match
        self.forget()
        self.matched += 1
        on_match(receipt.received)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None
