"""PX4 SITL's ground truth as a mocap system would see it (pure; used by ``px4_lab``).

PX4 streams SIH's ground truth as HIL_STATE_QUATERNION: the attitude as floats, but the
position as latitude/longitude in 1e-7 degrees (about 11 mm north, 7.5 mm east at the
SIH origin) and altitude in millimetres, and the velocity in cm/s. Differencing those
positions for a velocity would give 1 m/s spikes at 120 Hz, which no motion-capture
system shows. :class:`QuantisedPositionFilter` rebuilds a smooth position from both
fields: it integrates the velocity (whose quantisation is 1 cm/s) and pulls slowly
toward the quantised position, so the dynamics arrive without lag and the position
steps are averaged away. A vehicle at rest keeps whatever offset inside one
quantisation cell (≤ 6 mm) the fix settles on: a bias, not noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundctl.control.types import ConfigError, Vec

EARTH_RADIUS = 6371000.0
"""m: PX4's ``CONSTANTS_RADIUS_OF_EARTH`` (``src/lib/geo``)."""


@dataclass(frozen=True)
class GeodeticOrigin:
    """The local frame's origin: SIH's ``SIH_LOC_LAT0``, ``SIH_LOC_LON0`` (deg) and
    ``SIH_LOC_H0`` (m above mean sea level)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 489.4

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 < self.lat_deg < 90.0):
            raise ConfigError(f"origin latitude must be in (-90, 90) deg, got {self.lat_deg!r}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ConfigError(f"origin longitude must be in [-180, 180] deg, got {self.lon_deg!r}")
        if not math.isfinite(self.alt_m):
            raise ConfigError(f"origin altitude must be finite, got {self.alt_m!r}")

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> Vec:
        """NED metres of a geodetic point: PX4's ``MapProjection::project`` (azimuthal
        equidistant on a sphere), so the frame is the one PX4's own ground truth uses."""
        ref_lat, ref_lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_d_lon = math.cos(lon - ref_lon)
        arg = math.sin(ref_lat) * sin_lat + math.cos(ref_lat) * cos_lat * cos_d_lon
        c = math.acos(min(max(arg, -1.0), 1.0))
        k = c / math.sin(c) if c > 0.0 else 1.0
        north = k * (math.cos(ref_lat) * sin_lat - math.sin(ref_lat) * cos_lat * cos_d_lon)
        east = k * cos_lat * math.sin(lon - ref_lon)
        return np.array([north * EARTH_RADIUS, east * EARTH_RADIUS, self.alt_m - alt_m])


class QuantisedPositionFilter:
    """Smooth position from a quantised position and a finer velocity, per axis:
    ``p̂ ← p̂ + v̄ Δt + (Δt/τ)(p_q − p̂)`` with ``v̄`` the mean of the step's two velocity
    samples. The velocity path has no lag; the position correction is a first-order
    low-pass of time constant ``τ`` on the quantisation error only."""

    def __init__(self, time_constant: float = 0.3, max_gap: float = 0.25) -> None:
        if not (math.isfinite(time_constant) and time_constant > 0.0):
            raise ConfigError(f"time constant must be > 0 s, got {time_constant!r}")
        if not (math.isfinite(max_gap) and max_gap > 0.0):
            raise ConfigError(f"max gap must be > 0 s, got {max_gap!r}")
        self.time_constant = time_constant
        self.max_gap = max_gap
        """s: after a longer gap the filter restarts on the quantised position."""
        self.position: Vec | None = None
        self.velocity = np.zeros(3)
        self.time = -math.inf

    def update(self, t: float, quantised_position: Vec, velocity: Vec) -> Vec:
        """The smoothed position at ``t`` given this sample."""
        p = np.asarray(quantised_position, dtype=np.float64)
        v = np.asarray(velocity, dtype=np.float64)
        dt = t - self.time
        if self.position is None or not 0.0 <= dt <= self.max_gap:
            self.position = p.copy()  # first sample, a gap, or time going backwards
        elif dt > 0.0:
            predicted = self.position + 0.5 * (self.velocity + v) * dt
            self.position = predicted + min(dt / self.time_constant, 1.0) * (p - predicted)
        self.velocity = v.copy()
        self.time = t
        return self.position.copy()
