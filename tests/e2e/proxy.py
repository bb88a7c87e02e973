"""A loopback UDP relay between a vehicle and its ground station that can freeze: while
frozen it drops every datagram both ways, as a radio link that stops carrying does; while
its uplink is muted it drops only the ground station's (the vehicle still talks)."""

from __future__ import annotations

import select
import socket
import threading
import time


class FreezableLink:
    """The vehicle sends to ``vehicle_port`` (its ``udpout`` target); the relay sends on
    to ``ground_port`` (the ground side's ``udpin``) from the same socket, so the ground
    side's replies come back through it and on to the vehicle."""

    def __init__(self, vehicle_port: int, ground_port: int) -> None:
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", vehicle_port))
        self.ground = ("127.0.0.1", ground_port)
        self.vehicle: tuple[str, int] | None = None
        self.frozen = threading.Event()
        self.uplink_muted = threading.Event()
        self.dropped = 0
        self.relayed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="freezable-link", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sock = self.vehicle_side
        while not self._stop.is_set():
            ready, _, _ = select.select([sock], [], [], 0.05)
            if not ready:
                continue
            try:
                data, address = sock.recvfrom(65535)
            except OSError:
                continue
            uplink = address == self.ground
            if self.frozen.is_set() or (uplink and self.uplink_muted.is_set()):
                self.dropped += 1
                continue
            try:
                if uplink:
                    if self.vehicle is not None:
                        sock.sendto(data, self.vehicle)
                else:
                    self.vehicle = address
                    sock.sendto(data, self.ground)
                self.relayed += 1
            except OSError:  # the far side is not listening (yet): like a lost packet
                continue

    def freeze(self, seconds: float) -> None:
        """Drop everything for ``seconds`` (blocks for that long)."""
        self.frozen.set()
        time.sleep(seconds)
        self.frozen.clear()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.vehicle_side.close()
