"""The wire: one MAVLink endpoint per link (pymavlink), each datagram parsed on its
own, with its stream rates and counters."""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from labspec import receipts


@dataclass
class LinkStats:
    received: int = 0
    sent: int = 0
    malformed: int = 0
    rejected: int = 0
    window_received: int = 0
    window_sent: int = 0


class ReceiptSender:
    """Tells groundctl (or a test), in loopback, when each attitude setpoint and each
    command arrived (:mod:`labspec.receipts`); a datagram nobody receives is simply lost."""

    def __init__(self, host: str, port: int) -> None:
        self.address = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sent = 0

    def send(self, received: float, quaternion: Any, thrust: float) -> None:
        self._send(receipts.encode(received, tuple(quaternion), thrust))

    def send_command(self, received: float, msg: Any) -> None:
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        self._send(receipts.encode_command(received, msg.command, source,
                                           (msg.param1, msg.param2)))  # fmt: skip

    def _send(self, datagram: bytes) -> None:
        try:
            self.sock.sendto(datagram, self.address)
        except OSError:  # nobody listening (yet): as any datagram
            return
        self.sent += 1

    def close(self) -> None:
        self.sock.close()


class Link:
    """One MAVLink endpoint with its own stream rates and counters."""

    def __init__(self, url: str, rates: dict[str, float], name: str) -> None:
        self.url = url
        self.name = name
        self.conn = mavutil.mavlink_connection(
            url, source_system=1, source_component=1, dialect="common", autoreconnect=True
        )
        self.parser = mavlink.MAVLink(None, 1, 1)
        self.parser.robust_parsing = True
        self.default_rates = dict(rates)
        self.rates = dict(rates)
        self.next_due = {name: 0.0 for name in rates}
        self.stats = LinkStats()

    def receive(self) -> list[Any]:
        """Every message waiting now, each with ``received_at`` (CLOCK_MONOTONIC s). Each
        UDP datagram is parsed on its own, so a truncated or corrupt frame costs only its
        datagram; bad frames are counted."""
        out: list[Any] = []
        sock = getattr(self.conn, "port", None)
        for _ in range(1000):
            try:
                data, address = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later call
                break
            received = time.monotonic()
            if getattr(self.conn, "udp_server", False):
                self.conn.clients.add(address)
                self.conn.clients_last_alive[address] = time.time()
            for msg in self._parse(data):
                msg.received_at = received  # when it came off the socket (receipts)
                out.append(msg)
        return out

    def socket(self) -> Any:
        """The UDP socket, for waiting on it."""
        return getattr(self.conn, "port", None)

    def _parse(self, datagram: bytes) -> list[Any]:
        parser = self.parser
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        parser.have_prefix_error = False
        try:
            messages = parser.parse_buffer(datagram) or []
        except Exception:
            self.stats.malformed += 1
            return []
        good = []
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.stats.malformed += 1
            else:
                good.append(msg)
        if len(parser.buf) - parser.buf_index > 0:
            self.stats.malformed += 1  # a frame cut short at the end of the datagram
        self.stats.received += len(good)
        self.stats.window_received += len(good)
        return good

    def send(self, msg: Any) -> None:
        try:
            self.conn.mav.send(msg)
        except OSError:  # nobody listening yet (ICMP unreachable): drop, like PX4
            return
        self.stats.sent += 1
        self.stats.window_sent += 1

    def set_interval(self, name: str, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL: µs between messages, −1 off, 0 back to default."""
        if interval_us < 0:
            self.rates.pop(name, None)
        elif interval_us == 0:
            if name in self.default_rates:
                self.rates[name] = self.default_rates[name]
            else:
                self.rates.pop(name, None)
        else:
            self.rates[name] = 1e6 / interval_us
            self.next_due.setdefault(name, 0.0)

    def due(self, t: float) -> list[str]:
        names = []
        for name, hz in self.rates.items():
            if hz <= 0 or t + 1e-9 < self.next_due.get(name, 0.0):
                continue
            names.append(name)
            last = self.next_due.get(name, 0.0)
            self.next_due[name] = max(last + 1.0 / hz, t)
        return names

    def close(self) -> None:
        self.conn.close()
