"""Mixer, eq. (5): ``[U, τx, τy, τz]`` → four motor throttles of an X quadrotor.

Each channel is scaled by its power coefficient ``ε`` (Table 4) into throttle units and
distributed with the signs of the X allocation (motor order of
:mod:`labspec.vehicle`). Saturation keeps attitude authority first, as
PX4's mixer does: roll/pitch are scaled down only if their spread alone exceeds the
throttle range, then yaw is reduced, then the collective is shifted into range.
"""

from __future__ import annotations

import numpy as np

from groundctl.control.jit import compiled
from groundctl.control.types import Vec

MIX_SIGNS = np.array(
    [
        [-1.0, 1.0, 1.0],  # 1 front-right, CCW
        [1.0, -1.0, 1.0],  # 2 rear-left, CCW
        [1.0, 1.0, -1.0],  # 3 front-left, CW
        [-1.0, -1.0, -1.0],  # 4 rear-right, CW
    ]
)
"""Throttle sign of ``(τx, τy, τz)`` per motor: roll right needs the left motors,
pitch up the front ones, yaw right the counter-clockwise ones."""

THRUST_LIMITED, ROLL_PITCH_LIMITED, YAW_LIMITED = 1, 2, 4
"""Bits of the saturation flags :func:`mix` returns."""


def _spread(rp: Vec, yaw: Vec, k: float) -> float:
    lo, hi = 1e9, -1e9
    for i in range(4):
        d = rp[i] + k * yaw[i]
        lo = min(lo, d)
        hi = max(hi, d)
    return hi - lo


_spread_c = compiled(_spread)


def mix(channels: Vec, power: Vec, signs: Vec, throttle: Vec, applied: Vec) -> int:
    """Throttles (into ``throttle``) for ``channels = [U, τx, τy, τz]`` (N, N·m), and the
    channels actually produced in the same units (into ``applied``); returns the
    saturation flags."""
    flags = 0
    collective = power[0] * channels[0]
    roll = power[1] * channels[1]
    pitch = power[2] * channels[2]
    yaw = power[3] * channels[3]
    rp = np.empty(4)
    yw = np.empty(4)
    for i in range(4):
        rp[i] = signs[i, 0] * roll + signs[i, 1] * pitch
        yw[i] = signs[i, 2] * yaw
    spread = _spread_c(rp, yw, 0.0)
    if spread > 1.0:
        roll /= spread
        pitch /= spread
        for i in range(4):
            rp[i] /= spread
        flags |= ROLL_PITCH_LIMITED
    k = 1.0
    if _spread_c(rp, yw, 1.0) > 1.0:
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if _spread_c(rp, yw, mid) > 1.0:
                hi = mid
            else:
                lo = mid
        k = lo
        yaw *= k
        flags |= YAW_LIMITED
    low, high = 1e9, -1e9
    for i in range(4):
        d = rp[i] + k * yw[i]
        low = min(low, d)
        high = max(high, d)
    shifted = min(max(collective, -low), 1.0 - high)
    if shifted != collective:
        flags |= THRUST_LIMITED
    for i in range(4):
        throttle[i] = shifted + rp[i] + k * yw[i]
    applied[0] = shifted / power[0]
    applied[1] = roll / power[1]
    applied[2] = pitch / power[2]
    applied[3] = yaw / power[3]
    return flags


mix_compiled = compiled(mix)
"""Compiled :func:`mix`."""
