"""The guard's decision (DESIGN 6): pure, so the runtime, the console and the bench's
lost-control verdict judge a flight by the same rules."""

from __future__ import annotations

import math

import numpy as np

from groundctl.mission.schema import GuardLimits, plain
from groundctl.mocap.source import PoseSample


def guard_reason(
    limits: GuardLimits,
    sample: PoseSample | None,
    now: float,
    tick_late: float,
    pose_rate: float,
    link_age: float = 0.0,
    rate_window: tuple[float, float] | None = None,
) -> str | None:
    """Why the flight must stop now, or None. Pure: every input is given."""
    if link_age > limits.link_timeout:
        return f"link lost: no telemetry for {link_age:.1f} s (limit {limits.link_timeout:g})"
    if sample is None:
        return "no mocap sample"
    age = now - sample.received
    if age > limits.mocap_timeout:
        limit = limits.mocap_timeout * 1e3
        return f"mocap stale: newest sample {age * 1e3:.0f} ms old (limit {limit:.0f})"
    low, high = rate_window or limits.mocap_rate_window
    if pose_rate > 0 and not low <= pose_rate <= high:
        return f"mocap rate {pose_rate:.0f} Hz outside [{low:g}, {high:g}]"
    north, east, down = sample.position.tolist()  # plain floats, no generators: every tick
    fence_low, fence_high = limits.geofence_min, limits.geofence_max
    (north_low, east_low, down_low), (north_high, east_high, down_high) = fence_low, fence_high
    inside = north_low <= north <= north_high and east_low <= east <= east_high
    if not (inside and down_low <= down <= down_high):
        return (f"geofence: position {plain(sample.position)} outside "
                f"{plain(np.array(fence_low))}..{plain(np.array(fence_high))}")  # fmt: skip
    altitude = -down
    if altitude > limits.max_altitude:
        return f"altitude {altitude:.2f} m above {limits.max_altitude:g}"
    if altitude < limits.min_altitude:
        return f"altitude {altitude:.2f} m below {limits.min_altitude:g}"
    w, x, y, z = sample.attitude.tolist()
    # the body z axis's downward component, cos(roll)·cos(pitch) = 1 − 2(x² + y²)
    cos_tilt = (1.0 - 2.0 * (x * x + y * y)) / (w * w + x * x + y * y + z * z)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
    if tilt > limits.max_tilt_deg:
        return f"tilt {tilt:.1f}° above {limits.max_tilt_deg:g}°"
    if tick_late > limits.late_loop:
        return f"control loop {tick_late * 1e3:.0f} ms late (limit {limits.late_loop * 1e3:.0f})"
    return None
