"""Our own NatNet client (asyncio UDP): never blocks, exposes NatNet's latency fields.

Handshake as the official SDK: NAT_CONNECT → SERVERINFO (data port, multicast group),
REQUEST_MODELDEF → rigid-body names; then frames arrive by multicast (joined on the
server's interface) or, in unicast, on the command socket, which also sends the
keep-alives Motive expects. Every datagram is decoded defensively: anything malformed
is counted and dropped.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time
from collections.abc import Callable

import numpy as np

from groundctl.control.types import ConfigError
from groundctl.mocap.source import MocapStats, PoseSample, PoseTracker
from labspec import natnet
from labspec.frames import FrameConvention
from labspec.ranges import obeys

REPLY_QUEUE = 64
"""Replies held for the handshake at most: a server (or anyone) may send more."""


class MocapError(RuntimeError):
    """The mocap system cannot be reached or does not stream what was asked for."""


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: object) -> None:
        self.on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.on_datagram(data)  # type: ignore[operator]


class NatNetSource:
    """Poses of one rigid body from a NatNet (OptiTrack Motive) server."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        body: str | None = None,
        command_port: int = natnet.COMMAND_PORT,
        convention: FrameConvention | None = None,
        interface: str = "127.0.0.1",
        velocity_cutoff_hz: float = 20.0,
    ) -> None:
        self.host = host
        self.body = body or ""
        self.command_port = command_port
        self.convention = convention or FrameConvention("motive-y-up")
        self.interface = interface
        self.tracker = PoseTracker(self.body, velocity_cutoff_hz)
        self.info: natnet.ServerInfo | None = None
        self.names: dict[int, str] = {}
        self.body_id: int | None = None
        self._replies: asyncio.Queue[tuple[int, bytes]] | None = None
        self.replies_dropped = 0
        """Command-socket replies nobody waits for (after the handshake, or past
        REPLY_QUEUE during it): counted, never stored."""
        self._transports: list[asyncio.DatagramTransport] = []
        self._keepalive: asyncio.Task[None] | None = None

    # -- lifecycle ---------------------------------------------------------------------
    async def start(self, timeout: float = 5.0) -> None:
        if self._transports:  # a second start would receive every frame twice
            raise MocapError(f"NatNet source {self.host}:{self.command_port} already started")
        loop = asyncio.get_running_loop()
        self._replies = asyncio.Queue(maxsize=REPLY_QUEUE)
        command, _ = await loop.create_datagram_endpoint(
            lambda: _Datagrams(self._on_command_datagram),
            remote_addr=(self.host, self.command_port),
        )
        self._transports.append(command)
        self._command = command
        info_payload = await self._ask(natnet.encode_connect(), natnet.NAT_SERVERINFO, timeout)
        self.info = natnet.decode_server_info(info_payload)
        model = await self._ask(
            natnet.encode_request(natnet.NAT_REQUEST_MODELDEF), natnet.NAT_MODELDEF, timeout
        )
        self.names = natnet.decode_model_definitions(model)
        if not self.names:
            raise MocapError(f"NatNet server {self.host} defines no rigid bodies")
        if not self.body:
            self.body = next(iter(self.names.values()))
            self.tracker.body = self.body
        matches = [i for i, name in self.names.items() if name == self.body]
        if not matches:
            known = ", ".join(sorted(self.names.values()))
            raise MocapError(f"no rigid body named {self.body!r} on {self.host} (it has: {known})")
        self.body_id = matches[0]
        self._replies = None  # the handshake is over: later replies are only counted
        if self.info.multicast:
            sock = self._multicast_socket(self.info)
            data, _ = await loop.create_datagram_endpoint(
                lambda: _Datagrams(self._on_frame_datagram), sock=sock
            )
            self._transports.append(data)
        else:
            self._keepalive = asyncio.create_task(self._keep_alive())

    def _multicast_socket(self, info: natnet.ServerInfo) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if hasattr(socket, "SO_REUSEPORT"):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        try:
            sock.bind(("", info.data_port))
            membership = socket.inet_aton(info.multicast_group) + socket.inet_aton(self.interface)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
        except OSError as err:
            sock.close()
            raise MocapError(
                f"cannot join NatNet multicast {info.multicast_group}:{info.data_port} on "
                f"{self.interface}: {err.strerror}"
            ) from None
        sock.setblocking(False)
        return sock

    async def _ask(self, request: bytes, expected: int, timeout: float) -> bytes:
        assert self._replies is not None
        deadline = time.monotonic() + timeout
        while True:
            self._command.sendto(request)
            try:
                remaining = max(0.05, min(0.5, deadline - time.monotonic()))
                while True:
                    message, payload = await asyncio.wait_for(self._replies.get(), remaining)
                    if message == expected:
                        return payload
            except TimeoutError:
                if time.monotonic() >= deadline:
                    raise MocapError(
                        f"no NatNet server answered at {self.host}:{self.command_port} within "
                        f"{timeout:g} s: is Motive streaming (Data Streaming pane, "
                        "Broadcast Frame Data on) and the address right?"
                    ) from None

    async def _keep_alive(self) -> None:
        while True:
            self._command.sendto(natnet.encode_request(natnet.NAT_KEEPALIVE))
            await asyncio.sleep(1.0)

    async def stop(self) -> None:
        if self._keepalive is not None:
            self._keepalive.cancel()
        for transport in self._transports:
            transport.close()
        self._transports.clear()

    # -- data ----------------------------------------------------------------------------
    def _on_command_datagram(self, data: bytes) -> None:
        try:
            message, payload = natnet.split(data)
        except natnet.NatNetError:
            self.tracker.malformed()
            return
        if message == natnet.NAT_FRAMEOFDATA:
            self._on_frame(payload)
        elif self._replies is None or self._replies.full():
            self.replies_dropped += 1
        else:
            self._replies.put_nowait((message, payload))

    def _on_frame_datagram(self, data: bytes) -> None:
        try:
            message, payload = natnet.split(data)
        except natnet.NatNetError:
            self.tracker.malformed()
            return
        if message != natnet.NAT_FRAMEOFDATA:
            self.tracker.malformed()
            return
        self._on_frame(payload)

    def _on_frame(self, payload: bytes) -> None:
        received = time.monotonic()
        try:
            frame = natnet.decode_frame(payload)
        except natnet.NatNetError:
            self.tracker.malformed()
            return
        body = next((b for b in frame.bodies if b.id == self.body_id), None)
        if body is None:
            return
        qx, qy, qz, qw = body.quaternion
        valid = body.tracking_valid
        if valid:  # the tracker refuses, and counts, a pose outside labspec.ranges
            # to_ned normalises: the rule is checked here, on the norm as it came
            if obeys("quaternion norm", math.hypot(qw, qx, qy, qz)):
                position, attitude = self.convention.to_ned(body.position, (qw, qx, qy, qz))
            else:
                position, attitude = np.array(body.position), np.full(4, np.nan)
        else:
            position, attitude = np.full(3, np.nan), np.array([1.0, 0.0, 0.0, 0.0])
        assert self.info is not None
        latency = (frame.transmit - frame.camera_mid_exposure) / self.info.clock_frequency
        self.tracker.add(
            position, attitude, valid, received, frame.timestamp, latency, frame.number
        )

    # -- MocapSource -----------------------------------------------------------------------
    def latest(self) -> PoseSample | None:
        return self.tracker.latest_good

    def stats(self) -> MocapStats:
        return self.tracker.stats()

    def on_pose(self, listener: Callable[[PoseSample], None]) -> Callable[[], None]:
        return self.tracker.subscribe(listener)


def parse_url(url: str) -> tuple[str, str, int | None]:
    """``scheme://host[:port]`` → ``(scheme, host, port)``; schemes natnet, optitrack,
    vicon, qualisys, vrpn."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in ("natnet", "optitrack", "vicon", "qualisys", "vrpn"):
        raise ConfigError(
            f"mocap URL {url!r}: use natnet://HOST, optitrack://HOST, vicon://HOST, "
            "qualisys://HOST or vrpn://HOST"
        )
    host, colon, port = rest.partition(":")
    if not host:
        raise ConfigError(f"mocap URL {url!r} has no host")
    try:
        return scheme, host, int(port) if colon else None
    except ValueError:
        raise ConfigError(f"mocap URL {url!r}: port {port!r} is not a number") from None
