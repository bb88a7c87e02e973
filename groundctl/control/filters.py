"""PX4's second-order low-pass (``math::LowPassFilter2p``): a Butterworth biquad by the
bilinear transform with the cutoff prewarped, in direct form II.

The PX4-style inner loop filters its gyro at IMU_GYRO_CUTOFF (40 Hz) and the D term's
angular acceleration at IMU_DGYRO_CUTOFF (20 Hz) with it, as PX4's VehicleAngularVelocity
does. The step is a kernel (:mod:`groundctl.control.jit`): the simulator compiles it.
"""

from __future__ import annotations

import math

from groundctl.control.types import Num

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
