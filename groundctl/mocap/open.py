"""Choose the mocap backend by URL (DESIGN 6)."""

from __future__ import annotations

from groundctl.mocap.libmocap import MotionCaptureSource
from groundctl.mocap.natnet_client import NatNetSource, parse_url
from groundctl.mocap.source import MocapSource
from labspec.frames import FrameConvention


def open_source(
    url: str, body: str | None = None, convention: FrameConvention | None = None
) -> MocapSource:
    """``natnet://host[:port]``: our NatNet client (latency fields, never blocks);
    ``optitrack://``, ``vicon://``, ``qualisys://``, ``vrpn://``: libmotioncapture."""
    scheme, host, port = parse_url(url)
    if scheme == "natnet":
        return NatNetSource(host, body, port or 1510, convention)
    if not body:
        raise ValueError(f"{url}: name the rigid body to follow")
    return MotionCaptureSource(scheme, host, body, port, convention)
