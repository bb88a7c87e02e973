"""Real lab systems through ``motioncapture`` (libmotioncapture, IMRCLab): OptiTrack,
Vicon, Qualisys and VRPN, with its sharp edges wrapped.

- ``connect()`` blocks forever and holds the GIL when no server answers: the server is
  probed first with a timeout (NatNet handshake for OptiTrack, a TCP connect for Vicon,
  Qualisys and VRPN), and only then is ``connect()`` called, in a worker thread.
- ``waitForNextFrame()`` has no timeout: it runs in that thread; staleness is the age
  of the newest sample, which the caller watches.
- Lost bodies simply vanish from ``rigidBodies``: a frame without the body is recorded
  as not tracked.
- No timestamps reach Python: frames are stamped on arrival.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from groundctl.mocap.natnet_client import MocapError
from groundctl.mocap.source import MocapStats, PoseSample, PoseTracker
from labspec import natnet
from labspec.frames import FrameConvention

DEFAULT_PORTS = {"optitrack": natnet.COMMAND_PORT, "vicon": 801, "qualisys": 22222, "vrpn": 3883}


def probe(kind: str, host: str, port: int, timeout: float) -> None:
    """Raise :class:`MocapError` unless a server of ``kind`` answers within ``timeout``."""
    if kind == "optitrack":
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(timeout)
            sock.sendto(natnet.encode_connect(), (host, port))
            try:
                reply, _ = sock.recvfrom(65535)
                message, _ = natnet.split(reply)
            except (TimeoutError, OSError, natnet.NatNetError):
                message = -1
        if message != natnet.NAT_SERVERINFO:
            raise MocapError(
                f"no NatNet server answered at {host}:{port} within {timeout:g} s: is Motive "
                "streaming (Data Streaming pane, Broadcast Frame Data) and the address right?"
            )
        return
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return
    except OSError as err:
        raise MocapError(f"no {kind} server at {host}:{port}: {err}") from None


class MotionCaptureSource:
    """A rigid body from ``motioncapture.connect(kind, …)``, in NED/FRD."""

    def __init__(
        self,
        kind: str,
        host: str,
        body: str,
        port: int | None = None,
        convention: FrameConvention | None = None,
        interface: str = "127.0.0.1",
        velocity_cutoff_hz: float = 20.0,
    ) -> None:
        if kind not in DEFAULT_PORTS:
            raise MocapError(
                f"motioncapture backend {kind!r} unknown; use {', '.join(DEFAULT_PORTS)}"
            )
        self.kind = kind
        self.host = host
        self.body = body
        self.port = port or DEFAULT_PORTS[kind]
        self.convention = convention or FrameConvention(
            "motive-y-up" if kind == "optitrack" else "z-up-enu"
        )
        self.interface = interface
        self.tracker = PoseTracker(body, velocity_cutoff_hz)
        self.thread: threading.Thread | None = None
        self.running = False
        self.error: str | None = None

    def _config(self) -> dict[str, str]:
        if self.kind == "optitrack":
            return {
                "hostname": self.host,
                "interface_ip": self.interface,
                "port_command": str(self.port),
            }
        if self.kind == "qualisys":
            return {"hostname": self.host, "port": str(self.port)}
        return {"hostname": self.host}

    async def start(self, timeout: float = 5.0) -> None:
        await asyncio.to_thread(probe, self.kind, self.host, self.port, timeout)
        ready = threading.Event()
        self.running = True
        self.thread = threading.Thread(target=self._run, args=(ready,), daemon=True)
        self.thread.start()
        if not await asyncio.to_thread(ready.wait, timeout):
            raise MocapError(
                f"motioncapture {self.kind} at {self.host} did not connect in {timeout:g} s"
            )
        if self.error:
            raise MocapError(self.error)

    def _run(self, ready: threading.Event) -> None:
        try:
            import motioncapture

            capture: Any = motioncapture.connect(self.kind, self._config())
        except Exception as err:
            self.error = f"motioncapture {self.kind} at {self.host}: {err}"
            ready.set()
            return
        ready.set()
        while self.running:
            try:
                capture.waitForNextFrame()
            except Exception:
                self.tracker.malformed()
                continue
            received = time.monotonic()
            body = capture.rigidBodies.get(self.body)
            if body is None:  # libmotioncapture drops untracked bodies from the dict
                self.tracker.add(np.full(3, np.nan), np.array([1.0, 0, 0, 0]), False, received)
                continue
            r = body.rotation
            position, attitude = self.convention.to_ned(
                np.asarray(body.position, dtype=np.float64), np.array([r.w, r.x, r.y, r.z])
            )
            self.tracker.add(position, attitude, True, received)

    def latest(self) -> PoseSample | None:
        return self.tracker.latest_good

    def stats(self) -> MocapStats:
        return self.tracker.stats()

    def on_pose(self, listener: Callable[[PoseSample], None]) -> Callable[[], None]:
        return self.tracker.subscribe(listener)

    async def stop(self) -> None:
        self.running = False  # the worker ends after its next frame (it cannot be woken)
