"""An OptiTrack Motive look-alike: a NatNet 4.1 server for the simulated vehicle (DESIGN 5.5).

Command socket (default UDP 1510) answers NAT_CONNECT (any payload) with SERVERINFO,
REQUEST_MODELDEF with the rigid-body definition, NAT_REQUEST with an empty response,
and ignores KEEPALIVE. Frames go out at a fixed rate on absolute deadlines (a sleep loop
drifts to ~115 Hz for 120 Hz), by multicast on the loopback interface and, for clients
that connected, by unicast to their command address and data port.

Poses are the vehicle's ground truth ``latency`` s ago, in the Motive frame (Y-up or
Z-up), plus Gaussian position/attitude noise, timing jitter, random frame drops and
occlusion bursts (tracking-valid bit cleared).
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from groundctl.control.rotations import quat_from_euler, quat_multiply
from groundctl.control.types import ConfigError, Vec
from labspec import natnet
from labspec.frames import FrameConvention
from sim_bridge.sim import MocapModel


@dataclass(frozen=True)
class MocapOptions:
    host: str = "127.0.0.1"
    command_port: int = natnet.COMMAND_PORT
    data_port: int = natnet.DATA_PORT
    multicast: bool = True
    group: str = natnet.MULTICAST_GROUP
    rate_hz: float = MocapModel.rate_hz
    up_axis: str = "y"
    """``y`` (Motive's default) or ``z`` (Z-up, X forward: ``z-up-flu``)."""
    yaw_offset_deg: float = 0.0
    """deg about down from north to the mocap world's forward axis (a lab's floor frame
    not set up along north; groundctl's ``--mocap-yaw`` undoes it)."""
    body_yaw_deg: float = 0.0
    """deg the rigid body's forward axis is turned right of the vehicle's nose
    (groundctl's ``--mocap-body-yaw`` undoes it)."""
    position_noise: float = MocapModel.position_noise
    """m, standard deviation per axis."""
    attitude_noise_deg: float = MocapModel.attitude_noise_deg
    latency: float = MocapModel.latency
    """s between the pose and its transmission (camera exposure to send)."""
    jitter: float = 0.0002
    """s, standard deviation of the send time around its deadline."""
    drop_probability: float = 0.0
    """Chance that a frame is not sent at all."""
    occlusions_per_minute: float = 0.0
    occlusion_duration: tuple[float, float] = (0.05, 0.3)
    body_name: str = "vehicle"
    body_id: int = 1
    seed: int = 0
    _convention: FrameConvention = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 1000.0):
            raise ConfigError(f"mocap rate must be 1..1000 Hz, got {self.rate_hz!r}")
        if self.up_axis not in ("y", "z"):
            raise ConfigError(f"mocap up axis must be 'y' or 'z', got {self.up_axis!r}")
        for name in ("position_noise", "attitude_noise_deg", "latency", "jitter"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"mocap {name} must be >= 0, got {value!r}")
        if not 0.0 <= self.drop_probability < 1.0:
            raise ConfigError(
                f"mocap drop probability must be in [0, 1), got {self.drop_probability!r}"
            )
        if not (self.occlusions_per_minute >= 0.0):
            raise ConfigError("mocap occlusions per minute must be >= 0")
        lo, hi = self.occlusion_duration
        if not 0.0 < lo <= hi:
            raise ConfigError(f"mocap occlusion duration must be 0 < min <= max, got {(lo, hi)}")
        if not (math.isfinite(self.yaw_offset_deg) and math.isfinite(self.body_yaw_deg)):
            raise ConfigError("mocap yaw offsets must be finite")
        name = "motive-y-up" if self.up_axis == "y" else "z-up-flu"
        yaw = math.radians(self.yaw_offset_deg)
        align = tuple(float(v) for v in quat_from_euler(0.0, 0.0, math.radians(self.body_yaw_deg)))
        object.__setattr__(self, "_convention", FrameConvention(name, yaw, align))

    @property
    def convention(self) -> FrameConvention:
        return self._convention


@dataclass
class MocapServerStats:
    frames_sent: int = 0
    frames_dropped: int = 0
    frames_occluded: int = 0
    occlusions: int = 0
    clients: int = 0
    requests: int = 0
    malformed: int = 0


STATIC_AFTER = 0.5
"""s: a published pose this old is a still scene, not a lagging vehicle."""


class NatNetServer:
    """Serves the newest published pose; :meth:`publish` is called by the vehicle."""

    def __init__(self, options: MocapOptions) -> None:
        self.options = options
        self.rng = np.random.default_rng(options.seed)
        self.stats = MocapServerStats()
        self.history: deque[tuple[float, Vec, Vec]] = deque(maxlen=4096)
        self.clients: set[tuple[str, int]] = set()
        self.lock = threading.Lock()
        self.running = False
        self.streaming = True
        """False: frames stop (as when Motive stops streaming); commands still answer."""
        self.started = time.monotonic() - 1.0  # timestamps stay positive after latency
        self.last_error = ""
        self.command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.command.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.command.bind((options.host, options.command_port))
        except OSError as err:
            self.command.close()
            raise ConfigError(
                f"mocap: cannot bind the NatNet command port {options.host}:"
                f"{options.command_port} ({err.strerror}); is another server running?"
            ) from None
        self.command.settimeout(0.2)
        self.data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        self.data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        self.data.setsockopt(
            socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(options.host)
        )
        self.occluded_until = -math.inf
        self.next_occlusion = self._draw_occlusion(0.0)
        self.frame_number = 0
        self.threads: list[threading.Thread] = []

    def _draw_occlusion(self, now: float) -> float:
        rate = self.options.occlusions_per_minute / 60.0
        return math.inf if rate <= 0 else now + float(self.rng.exponential(1.0 / rate))

    # -- vehicle side ------------------------------------------------------------------
    def publish(self, position: Vec, attitude: Vec, stamp: float | None = None) -> None:
        """The vehicle's true body-origin pose (NED, quaternion FRD → NED) at monotonic
        time ``stamp`` (default now)."""
        with self.lock:
            at = time.monotonic() if stamp is None else stamp
            self.history.append((at, position.copy(), attitude.copy()))

    def _pose_at(self, t: float) -> tuple[float, Vec, Vec] | None:
        """The newest pose stamped at or before ``t`` (the oldest kept if none is)."""
        with self.lock:
            chosen = None
            for entry in reversed(self.history):
                chosen = entry
                if entry[0] <= t:
                    break
            return chosen

    # -- threads -----------------------------------------------------------------------
    def start(self) -> None:
        self.running = True
        for target in (self._serve_commands, self._stream_frames):
            thread = threading.Thread(target=target, name=f"natnet-{target.__name__}", daemon=True)
            thread.start()
            self.threads.append(thread)

    def stop(self) -> None:
        self.running = False
        for thread in self.threads:
            thread.join(timeout=2.0)
        self.command.close()
        self.data.close()

    def _serve_commands(self) -> None:
        opts = self.options
        info = natnet.encode_server_info(opts.data_port, opts.multicast, opts.group)
        model = natnet.encode_model_definitions([(opts.body_id, opts.body_name)])
        while self.running:
            try:
                datagram, address = self.command.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            try:
                message, _ = natnet.split(datagram)
            except natnet.NatNetError:
                self.stats.malformed += 1
                continue
            self.stats.requests += 1
            reply = None
            if message == natnet.NAT_CONNECT:
                reply = info
                with self.lock:
                    self.clients.add(address)
                    self.stats.clients = len(self.clients)
            elif message == natnet.NAT_REQUEST_MODELDEF:
                reply = model
            elif message == natnet.NAT_REQUEST:
                reply = struct.pack("<HHi", natnet.NAT_RESPONSE, 4, 0)
            elif message == natnet.NAT_REQUEST_FRAMEOFDATA:
                reply = self._frame(time.monotonic())
            elif message == natnet.NAT_DISCONNECT:
                with self.lock:
                    self.clients.discard(address)
            elif message != natnet.NAT_KEEPALIVE:
                reply = struct.pack("<HH", natnet.NAT_UNRECOGNIZED_REQUEST, 0)
            if reply is not None:
                with contextlib.suppress(OSError):
                    self.command.sendto(reply, address)

    def _frame(self, now: float) -> bytes | None:
        opts = self.options
        pose = self._pose_at(now - opts.latency)
        if pose is None:
            return None
        stamp, position, attitude = pose
        noisy = position + opts.position_noise * self.rng.standard_normal(3)
        angle = math.radians(opts.attitude_noise_deg) * self.rng.standard_normal(3)
        small = np.array([1.0, angle[0] / 2, angle[1] / 2, angle[2] / 2])
        noisy_q = quat_multiply(attitude, small / np.linalg.norm(small))
        p, q = opts.convention.from_ned(noisy, noisy_q)
        if now >= self.next_occlusion:
            self.occluded_until = now + float(self.rng.uniform(*opts.occlusion_duration))
            self.next_occlusion = self._draw_occlusion(self.occluded_until)
            self.stats.occlusions += 1
        tracked = now >= self.occluded_until
        if not tracked:
            self.stats.frames_occluded += 1
        self.frame_number += 1
        # The frame's time is its pose's (mid-exposure): when the vehicle lags (a
        # scheduling stall), a frame repeats an older pose with that pose's time, and
        # clients differencing positions on it still get true velocities. The latency
        # fields (transmit − exposure) then show the lag. A pose older than
        # STATIC_AFTER is a scene nobody moves: the cameras see it as it is now.
        seen = now - opts.latency
        exposure = int(((stamp if seen - stamp < STATIC_AFTER else seen) - self.started) * 1e6)
        ticks = max(int((now - self.started) * 1e6), exposure + 1000)
        body = natnet.RigidBodyPose(
            opts.body_id,
            (float(p[0]), float(p[1]), float(p[2])),
            (float(q[1]), float(q[2]), float(q[3]), float(q[0])),
            float(opts.position_noise),
            tracked,
        )
        frame = natnet.Frame(
            self.frame_number, (body,), exposure / 1e6, exposure, ticks - 1000, ticks
        )
        return natnet.encode_frame(frame)

    def _stream_frames(self) -> None:
        """Frames on absolute deadlines. After a stall the backlog goes out at no more
        than twice the rate (a burst would look like lost frames to clients that keep
        only the newest datagram, as libmotioncapture does)."""
        opts = self.options
        period = 1.0 / opts.rate_hz
        deadline = time.monotonic() + period
        last_send = -math.inf
        while self.running:
            jitter = float(np.clip(self.rng.normal(0.0, opts.jitter), -period / 2, period / 2))
            send_at = max(deadline + jitter, last_send + period / 2)
            wait = send_at - time.monotonic()
            if wait > 0:  # a sleep, never a spin: a spinning thread holds the GIL that
                time.sleep(wait)  # the vehicle's loop needs (Linux oversleeps ~0.1 ms)
            now = last_send = time.monotonic()
            deadline += period
            if now - deadline > 0.5:  # fell far behind (suspended): do not catch up
                deadline = now + period
            if not self.streaming:
                continue
            try:
                if self.rng.random() < opts.drop_probability:
                    self.stats.frames_dropped += 1
                    self.frame_number += 1
                    continue
                datagram = self._frame(now)
                if datagram is not None:
                    self._send(datagram)
            except (ValueError, OverflowError, struct.error) as err:  # never let it die
                self.stats.malformed += 1
                self.last_error = repr(err)

    def _send(self, datagram: bytes) -> None:
        """Multicast from the data socket; unicast from the command socket (clients that
        connected their command socket accept datagrams from that address only) to each
        client's command address and to its data port."""
        opts = self.options
        if opts.multicast:
            with contextlib.suppress(OSError):
                self.data.sendto(datagram, (opts.group, opts.data_port))
        else:
            with self.lock:
                clients = list(self.clients)
            for host, port in clients:
                for target in ((host, port), (host, opts.data_port)):
                    with contextlib.suppress(OSError):
                        self.command.sendto(datagram, target)
        self.stats.frames_sent += 1
