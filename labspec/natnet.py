"""The NatNet wire format (OptiTrack Motive), both directions, for stream version 4.1.

Every datagram is ``uint16 message id, uint16 payload bytes, payload``, little-endian.
The layouts follow the official NatNet SDK Python client (``__unpack_mocap_data``) and
libmotioncapture's ``optitrack.cpp`` (see ``shared/notes/mocap.md`` §2). Version 4.1 is
what we advertise: libmotioncapture mis-parses 4.2 model definitions with several bodies.

Pure functions: ``encode_*`` build datagrams (the simulator's Motive look-alike uses
them), ``decode_*`` parse them and raise :class:`NatNetError` for anything malformed.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST, NAT_RESPONSE = 0, 1, 2, 3
NAT_REQUEST_MODELDEF, NAT_MODELDEF, NAT_REQUEST_FRAMEOFDATA, NAT_FRAMEOFDATA = 4, 5, 6, 7
NAT_MESSAGESTRING, NAT_DISCONNECT, NAT_KEEPALIVE, NAT_UNRECOGNIZED_REQUEST = 8, 9, 10, 100

MULTICAST_GROUP = "239.255.42.99"
COMMAND_PORT, DATA_PORT = 1510, 1511
VERSION = (4, 1, 0, 0)
TRACKING_VALID = 0x01
MAX_DATAGRAM = 65503


class NatNetError(ValueError):
    """A datagram that is not valid NatNet 4.1."""


@dataclass(frozen=True)
class ServerInfo:
    name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_frequency: int
    """Ticks per second of the frame's high-resolution timestamps."""
    data_port: int
    multicast: bool
    multicast_group: str


@dataclass(frozen=True)
class RigidBodyPose:
    """One rigid body in a frame, in the server's own frame (Motive: Y-up, metres)."""

    id: int
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    """``(qx, qy, qz, qw)`` as on the wire."""
    mean_error: float
    tracking_valid: bool


@dataclass(frozen=True)
class Frame:
    number: int
    bodies: tuple[RigidBodyPose, ...]
    timestamp: float
    """s since the server started."""
    camera_mid_exposure: int
    camera_data_received: int
    transmit: int
    """High-resolution ticks; latency = differences / ``clock_frequency``."""


def _header(message: int, payload: bytes) -> bytes:
    return struct.pack("<HH", message, len(payload)) + payload


def split(datagram: bytes) -> tuple[int, bytes]:
    """``(message id, payload)``; the declared length must match the datagram."""
    if len(datagram) < 4:
        raise NatNetError(f"datagram of {len(datagram)} bytes is shorter than its header")
    message, size = struct.unpack_from("<HH", datagram)
    if size != len(datagram) - 4:
        raise NatNetError(
            f"message {message} declares {size} bytes but carries {len(datagram) - 4}"
        )
    return message, datagram[4:]


def encode_connect(version: tuple[int, int, int, int] = VERSION) -> bytes:
    """The official SDK's NAT_CONNECT: "Ping", the requested version at 265..268."""
    payload = bytearray(271)
    payload[0:4] = b"Ping"
    payload[265:269] = bytes(version)
    return _header(NAT_CONNECT, bytes(payload))


def encode_request(message: int, text: str = "") -> bytes:
    payload = text.encode() + b"\0" if text else b""
    return _header(message, payload)


def encode_server_info(
    data_port: int, multicast: bool, group: str = MULTICAST_GROUP, frequency: int = 1_000_000
) -> bytes:
    name = b"Motive".ljust(256, b"\0")
    address = bytes(int(part) for part in group.split("."))
    payload = name + bytes((3, 1, 0, 0)) + bytes(VERSION)
    payload += struct.pack("<QHB", frequency, data_port, 1 if multicast else 0) + address
    return _header(NAT_SERVERINFO, payload)


def decode_server_info(payload: bytes) -> ServerInfo:
    if len(payload) < 279:
        raise NatNetError(f"SERVERINFO needs 279 bytes, got {len(payload)}")
    name = payload[:256].split(b"\0", 1)[0].decode(errors="replace")
    app = tuple(payload[256:260])
    version = tuple(payload[260:264])
    frequency, port, multicast = struct.unpack_from("<QHB", payload, 264)
    group = ".".join(str(b) for b in payload[275:279])
    return ServerInfo(name, app, version, frequency, port, bool(multicast), group)  # type: ignore[arg-type]


def encode_model_definitions(bodies: list[tuple[int, str]]) -> bytes:
    """NAT_MODELDEF (4.1) with one rigid-body description per ``(id, name)``."""
    payload = struct.pack("<i", len(bodies))
    for body_id, name in bodies:
        description = name.encode() + b"\0" + struct.pack("<ii3fi", body_id, -1, 0.0, 0.0, 0.0, 0)
        payload += struct.pack("<ii", 1, len(description)) + description  # type 1, sizeInBytes
    return _header(NAT_MODELDEF, payload)


def decode_model_definitions(payload: bytes) -> dict[int, str]:
    """Rigid-body ids → names; other dataset types are skipped by their byte count."""
    try:
        (count,) = struct.unpack_from("<i", payload)
        if not 0 <= count <= 10_000:
            raise NatNetError(f"MODELDEF claims {count} datasets")
        offset, names = 4, {}
        for _ in range(count):
            kind, size = struct.unpack_from("<ii", payload, offset)
            offset += 8
            if size < 0 or offset + size > len(payload):
                raise NatNetError("MODELDEF dataset overruns the datagram")
            if kind == 1:
                end = payload.index(b"\0", offset, offset + size)
                name = payload[offset:end].decode(errors="replace")
                (body_id,) = struct.unpack_from("<i", payload, end + 1)
                names[body_id] = name
            offset += size
        return names
    except (struct.error, ValueError) as err:
        if isinstance(err, NatNetError):
            raise
        raise NatNetError(f"malformed MODELDEF: {err}") from None


_BODY = struct.Struct("<i3f4ffh")


def encode_frame(frame: Frame) -> bytes:
    """NAT_FRAMEOFDATA in the 4.1 layout (byte-count fields, precision timestamp)."""
    empty = struct.pack("<ii", 0, 0)  # a count of 0 and its byte count
    bodies = b"".join(
        _BODY.pack(
            b.id,
            *b.position,
            *b.quaternion,
            b.mean_error,
            TRACKING_VALID if b.tracking_valid else 0,
        )
        for b in frame.bodies
    )
    payload = struct.pack("<i", frame.number)
    payload += empty  # marker sets
    payload += empty  # unlabeled markers
    payload += struct.pack("<ii", len(frame.bodies), len(bodies)) + bodies
    payload += empty * 5  # skeletons, assets, labeled markers, force plates, devices
    seconds = math.floor(frame.timestamp)
    fraction = int((frame.timestamp - seconds) * 2**32) & 0xFFFFFFFF
    payload += struct.pack(
        "<IIdQQQIIhi", 0, 0, frame.timestamp, frame.camera_mid_exposure,
        frame.camera_data_received, frame.transmit, seconds & 0xFFFFFFFF, fraction, 0, 0,
    )  # fmt: skip
    return _header(NAT_FRAMEOFDATA, payload)


def _skip_section(payload: bytes, offset: int) -> int:
    count, size = struct.unpack_from("<ii", payload, offset)
    if count < 0 or size < 0 or offset + 8 + size > len(payload):
        raise NatNetError("frame section overruns the datagram")
    return offset + 8 + int(size)


def decode_frame(payload: bytes) -> Frame:
    """Parse NAT_FRAMEOFDATA (4.1); every count and size is checked against the datagram."""
    try:
        (number,) = struct.unpack_from("<i", payload)
        offset = _skip_section(payload, 4)  # marker sets
        offset = _skip_section(payload, offset)  # unlabeled markers
        count, size = struct.unpack_from("<ii", payload, offset)
        offset += 8
        if count < 0 or count * _BODY.size != size or offset + size > len(payload):
            raise NatNetError(f"frame claims {count} rigid bodies in {size} bytes")
        bodies = []
        for _ in range(count):
            body_id, x, y, z, qx, qy, qz, qw, error, params = _BODY.unpack_from(payload, offset)
            offset += _BODY.size
            # a sum of float32s is finite exactly when each one is (no overflow in float64)
            valid = bool(params & TRACKING_VALID) and math.isfinite(x + y + z + qx + qy + qz + qw)
            bodies.append(RigidBodyPose(body_id, (x, y, z), (qx, qy, qz, qw), error, valid))
        for _ in range(5):
            offset = _skip_section(payload, offset)
        _, _, timestamp, mid, received, transmit = struct.unpack_from("<IIdQQQ", payload, offset)
        if not math.isfinite(timestamp):
            raise NatNetError("frame timestamp is not finite")
        return Frame(number, tuple(bodies), timestamp, mid, received, transmit)
    except struct.error as err:
        raise NatNetError(f"truncated frame: {err}") from None
