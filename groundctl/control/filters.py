"""Filters: PX4's second-order low-pass (``math::LowPassFilter2p``: a Butterworth biquad
by the bilinear transform with the cutoff prewarped, in direct form II) and the velocity
filter both groundctl's mocap tracker and the simulator's outer loops use
(:class:`VelocityFilter`).

The PX4-style inner loop filters its gyro at IMU_GYRO_CUTOFF (40 Hz) and the D term's
angular acceleration at IMU_DGYRO_CUTOFF (20 Hz) with it, as PX4's VehicleAngularVelocity
does. The step is a kernel (:mod:`groundctl.control.jit`): the simulator compiles it.
"""

from __future__ import annotations

import math

import numpy as np

from groundctl.control.types import ConfigError, Num, Vec

Coefficients = tuple[float, float, float, float, float]
PASS_THROUGH: Coefficients = (1.0, 0.0, 0.0, 0.0, 0.0)


def lowpass2p_coefficients(sample_hz: float, cutoff_hz: float) -> Coefficients:
    """``(b0, b1, b2, a1, a2)``; a cutoff at or above Nyquist (or ≤ 0) disables the
    filter, as PX4 does."""
    if not (sample_hz > 0.0 and 0.0 < cutoff_hz < sample_hz / 2.0):
        return PASS_THROUGH
    ohm = math.tan(math.pi * cutoff_hz / sample_hz)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c,
            (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c)  # fmt: skip


def lowpass2p_step(
    sample: Num, d1: Num, d2: Num, b0: float, b1: float, b2: float, a1: float, a2: float
) -> tuple[Num, Num, Num]:
    """One sample through the biquad: ``(output, d1, d2)`` after it (direct form II)."""
    d0 = sample - d1 * a1 - d2 * a2
    return d0 * b0 + d1 * b1 + d2 * b2, d0, d1


def lowpass2p_rest(value: float, a1: float, a2: float) -> float:
    """The delay elements that hold the filter at rest on ``value`` (PX4's ``reset``)."""
    gain = 1.0 + a1 + a2
    return value / gain if abs(gain) > 1e-7 else value


MIN_DT = 1.0e-4
"""s: samples closer than this on their clock (10 kHz) are not differenced."""


class VelocityFilter:
    """Velocity by finite difference of positions, low-passed (first order, ``cutoff``).

    For a steady ramp the estimate lags by ``Δt/2 + 1/(2π f_c)``: the half sample of
    the difference plus the filter's group delay at low frequency (about 9 ms at 120 Hz
    and the default 20 Hz cutoff).
    """

    def __init__(self, cutoff_hz: float = 20.0) -> None:
        if not (math.isfinite(cutoff_hz) and cutoff_hz > 0.0):
            raise ConfigError(f"velocity cutoff must be > 0 Hz, got {cutoff_hz!r}")
        self.cutoff_hz = cutoff_hz
        self.time_constant = 1.0 / (2 * math.pi * cutoff_hz)
        # plain floats inside, arrays only out: this runs on every mocap frame's way to
        # the loop, where numpy's per-call cost on 3-vectors is most of the work
        self.last: tuple[float, list[float]] | None = None
        self.estimate = [0.0, 0.0, 0.0]

    @property
    def velocity(self) -> Vec:
        """The current estimate (m/s), a new array."""
        return np.array(self.estimate)

    def delay(self, dt: float) -> float:
        return dt / 2 + self.time_constant

    def reset(self) -> None:
        self.last = None
        self.estimate = [0.0, 0.0, 0.0]

    def update(self, t: float, position: Vec) -> Vec:
        """Difference ``position`` at time ``t`` (s) against the last; the new estimate."""
        x, y, z = now = np.asarray(position, dtype=np.float64).tolist()
        if self.last is not None:
            dt = t - self.last[0]
            if MIN_DT <= dt < 0.5:  # closer samples (a duplicate, a forged stamp): skipped
                last_x, last_y, last_z = self.last[1]
                alpha = dt / (dt + self.time_constant)
                v_x, v_y, v_z = self.estimate
                self.estimate = [
                    v_x + alpha * ((x - last_x) / dt - v_x),
                    v_y + alpha * ((y - last_y) / dt - v_y),
                    v_z + alpha * ((z - last_z) / dt - v_z),
                ]
            elif dt >= 0.5:  # a long gap: start over rather than difference across it
                self.estimate = [0.0, 0.0, 0.0]
        self.last = (t, now)
        return np.array(self.estimate)
