"""Setpoint receipts: the datagram, the listener on a real loopback socket, and the
log rows that wait for them."""

from __future__ import annotations

import asyncio
import math
import socket

import numpy as np

from groundctl.control.rotations import quat_from_euler
from groundctl.control.types import AttitudeThrustSetpoint
from groundctl.link.receipts import ReceiptListener
from groundctl.logs.writer import TICK_COLUMNS, FlightLog, read_ticks
from groundctl.runtime.flight import TickRows
from labspec import receipts


def test_a_receipt_round_trips_and_anything_else_is_refused() -> None:
    data = receipts.encode(12345.678901, (1.0, 0.0, 0.0, 0.0), 0.5)
    assert receipts.decode(data) == receipts.Receipt(12345.678901, (1.0, 0.0, 0.0, 0.0), 0.5)
    assert receipts.decode(data[:-1]) is None
    assert receipts.decode(b"XXXX" + data[4:]) is None
    assert receipts.decode(receipts.encode(math.nan, (1.0, 0.0, 0.0, 0.0), 0.5)) is None
    assert receipts.decode(receipts.LAYOUT.pack(receipts.MAGIC, 1.0, 1, 0, 0, 0, math.inf)) is None


def _send(port: int, roll: float, pitch: float, yaw: float, thrust: float, at: float) -> None:
    q = quat_from_euler(roll, pitch, yaw).astype(np.float32)  # as MAVLink carries it
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.sendto(receipts.encode(at, tuple(q), float(np.float32(thrust))), ("127.0.0.1", port))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_only_the_receipt_of_the_expected_setpoint_completes_it() -> None:
    async def scenario() -> tuple[list[float], ReceiptListener]:
        listener = ReceiptListener(_free_port())
        await listener.start()
        matched: list[float] = []
        try:
            listener.expect(0.1, -0.05, 0.3, 0.55, matched.append)
            _send(listener.port, 0.0, 0.0, 0.0, 0.55, 1.0)  # an older setpoint re-sent
            _send(listener.port, 0.1, -0.05, 0.3, 0.56, 2.0)  # another thrust
            await asyncio.sleep(0.05)
            assert matched == []
            _send(listener.port, 0.1, -0.05, 0.3, 0.55, 3.0)  # this one
            _send(listener.port, 0.1, -0.05, 0.3, 0.55, 4.0)  # MAVSDK's re-send of it
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.sendto(b"not a receipt", ("127.0.0.1", listener.port))
            await asyncio.sleep(0.05)
        finally:
            listener.close()
        return matched, listener

    matched, listener = asyncio.run(scenario())
    assert matched == [3.0]
    assert (listener.matched, listener.other, listener.malformed) == (1, 3, 1)


def test_a_row_waits_for_its_receipt_and_no_longer_than_the_next_row(tmp_path) -> None:
    log = FlightLog(tmp_path, "rows")
    listener = ReceiptListener(0)  # not started: receipts are handed in directly
    rows = TickRows(log, listener)
    sent = AttitudeThrustSetpoint(0.1, 0.0, 0.0, 0.5)
    width = len(TICK_COLUMNS) - 2  # all but vehicle_received and logged_at
    rows.write([1.0] * width, sent)
    assert read_ticks(tmp_path / log.folder.name)["t"] == []  # held for its receipt
    q = quat_from_euler(0.1, 0.0, 0.0)
    listener.on_datagram(receipts.encode(777.25, tuple(q), 0.5))
    rows.write([2.0] * width, sent)  # its receipt never comes
    rows.write([3.0] * width, None)  # nothing sent (a guard trip): written at once
    rows.flush()
    log.close()
    ticks = read_ticks(log.folder)
    assert ticks["t"] == [1.0, 2.0, 3.0]
    assert ticks["vehicle_received"][0] == 777.25
    assert all(math.isnan(v) for v in ticks["vehicle_received"][1:])
    assert listener.expected is None
