"""The vehicle's own position estimate, and external vision fused as PX4's EKF2 does
when ``EKF2_EV_CTRL`` asks for it (DESIGN 5.4).

Without vision the estimate is the truth plus a slowly wandering bias (a first-order
Gauss–Markov process, like a GNSS/EKF solution) and a little white noise. With vision
enabled (bits 0/1 of ``EKF2_EV_CTRL``), the newest fresh vision position, propagated
by the estimated velocity over its age plus ``EKF2_EV_DELAY``, replaces it; when vision
goes stale the local position becomes invalid, as an EV-only EKF2 would report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundctl.control.types import Vec

VISION_TIMEOUT = 0.5
"""s without a vision sample before the estimate stops using it (EKF2 ``EV`` timeout)."""


@dataclass(frozen=True)
class VisionSample:
    time: float
    """Simulated time it arrived, s."""
    position: Vec
    """NED, m."""
    source: str
    """``VISION_POSITION_ESTIMATE`` or ``ODOMETRY``."""


@dataclass(frozen=True)
class Estimate:
    position: Vec
    velocity: Vec
    valid: bool
    source: str
    """``own`` or ``vision``; ``none`` when invalid."""


class PositionEstimator:
    def __init__(
        self,
        seed: int,
        bias_sigma: float = 0.01,
        bias_time: float = 20.0,
        noise: float = 0.002,
        offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """``offset``: m added to every estimate, a local origin that is not the mocap's
        (an EKF2 reset or a moved global origin, ``sim-bridge --estimate-offset``)."""
        self.rng = np.random.default_rng(seed)
        self.offset = np.asarray(offset, dtype=np.float64)
        self.bias = np.zeros(3)
        self.bias_sigma = bias_sigma
        self.bias_time = bias_time
        self.noise = noise
        self.vision: VisionSample | None = None
        self.vision_count = 0
        self.last_time: float | None = None

    def add_vision(self, sample: VisionSample) -> None:
        self.vision = sample
        self.vision_count += 1

    def vision_fresh(self, t: float) -> bool:
        return self.vision is not None and t - self.vision.time < VISION_TIMEOUT

    def estimate(
        self, t: float, position: Vec, velocity: Vec, ev_ctrl: int, ev_delay_ms: float
    ) -> Estimate:
        """The estimate at ``t`` for a vehicle truly at ``position``/``velocity``."""
        dt = 0.0 if self.last_time is None else max(t - self.last_time, 0.0)
        self.last_time = t
        if dt > 0.0:
            rho = math.exp(-dt / self.bias_time)
            self.bias = rho * self.bias + self.bias_sigma * math.sqrt(1 - rho * rho) * (
                self.rng.standard_normal(3)
            )
        velocity_estimate = velocity + 0.01 * self.rng.standard_normal(3)
        if ev_ctrl & 0b11:
            if not self.vision_fresh(t):
                return Estimate(position.copy(), velocity_estimate, False, "none")
            assert self.vision is not None
            age = t - self.vision.time + ev_delay_ms * 1e-3
            fused = self.vision.position + velocity_estimate * age
            if not ev_ctrl & 0b10:  # horizontal only: height from the own estimate
                fused[2] = position[2] + self.bias[2]
            if not ev_ctrl & 0b01:
                fused[:2] = position[:2] + self.bias[:2]
            return Estimate(fused + self.offset, velocity_estimate, True, "vision")
        own = position + self.bias + self.noise * self.rng.standard_normal(3) + self.offset
        return Estimate(own, velocity_estimate, True, "own")
