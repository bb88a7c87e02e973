"""Attitude MCPCC (DESIGN 3.3): HOD3 on the commanded angle, an observer, eq. (40).

Per axis ``j ∈ {φ, θ, ψ}`` on ``ÿ_j = f_j + τ_j / I_j`` (eq. 7): the observer is CFO3
(``cfo-mcpcc``, angle and rate measured) or the IESO on the rate (``ieso-mcpcc``).
Angles are unwrapped internally so yaw crossing ±π is continuous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundctl.control.differentiators import HOD3
from groundctl.control.laws import mcpcc_second_order
from groundctl.control.observers import CFO3, IESO, OnRate, SecondOrderObserver
from groundctl.control.poles import mcpcc2_gains, validate_poles
from groundctl.control.rotations import wrap_angle
from groundctl.control.types import ConfigError, Vec, vec3

Triple = tuple[float, float, float]


@dataclass(frozen=True)
class AttitudeMCPCCConfig:
    """Paper Table 2 (φ, θ); yaw uses the roll values."""

    k1: Triple = (16.0, 16.0, 16.0)
    """Angle-error gain ``k_j1`` (eq. 16, 19: ``k1 = a1 a2``)."""
    k2: Triple = (16.0, 16.0, 16.0)
    """Rate-error gain ``k_j2`` (``k2 = a1 + a2``)."""
    hod_c: Triple = (10.0, 10.0, 10.0)
    """HOD3 pole ``c_j`` (rad/s), eq. (37)."""
    observer_omega: Triple = (2.3, 2.3, 2.3)
    """``ω_c`` (CFO3, eq. 34) or ``ω_e`` (IESO, eq. 33), rad/s."""
    observer: str = "cfo"
    """``cfo`` (CFO3) or ``ieso``."""

    @classmethod
    def from_poles(cls, a1: float, a2: float) -> AttitudeMCPCCConfig:
        """Gains from the error-dynamics poles ``(s + a1)(s + a2)`` (eq. 19) on every axis,
        the rest at the paper's values; the paper's ``k1 = k2 = 16`` are ``a = 8 ∓ 4√3``."""
        k1, k2 = mcpcc2_gains(a1, a2)
        return cls(k1=(float(k1),) * 3, k2=(float(k2),) * 3)

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "hod_c", "observer_omega"):
            validate_poles("attitude MCPCC", name, vec3(getattr(self, name), name))
        if self.observer not in ("cfo", "ieso"):
            raise ConfigError(f"attitude observer must be 'cfo' or 'ieso', got {self.observer!r}")


class AttitudeMCPCC:
    """Torque command ``τ = I (k1 e1 + k2 e2 + ŷ̈_d − f̂)`` (eq. 40) with
    ``e1 = ŷ_d − y`` and ``e2 = ŷ̇_d − ẏ`` from the HOD3 outputs."""

    def __init__(self, config: AttitudeMCPCCConfig, inertia: Vec, dt: float) -> None:
        self.config = config
        self.k1 = vec3(config.k1, "k1")
        self.k2 = vec3(config.k2, "k2")
        inertia = vec3(inertia, "inertia")
        validate_poles("attitude MCPCC", "inertia", inertia)
        self.b = 1.0 / inertia
        self.hod = HOD3(vec3(config.hod_c, "hod_c"), dt)
        omega = vec3(config.observer_omega, "observer_omega")
        self.observer: SecondOrderObserver = (
            CFO3(omega, dt) if config.observer == "cfo" else OnRate(IESO(omega, dt))
        )
        self.angles = np.zeros(3)
        self.f_hat = np.zeros(3)

    def _unwrap(self, angles: Vec) -> Vec:
        unwrapped: Vec = self.angles + wrap_angle(angles - self.angles)
        return unwrapped

    def reset(self, angles: Vec, rates: Vec) -> None:
        """Start at rest on the measured attitude: HOD on it, observer on it, ``f̂ = 0``."""
        self.angles = np.array(angles, dtype=np.float64)
        self.hod.reset(self.angles)
        self.observer.reset(self.angles, rates)

    def command(self, dt: float, angles: Vec, rates: Vec, angle_cmd: Vec) -> Vec:
        """Torque (N·m) for measured Euler angles and Euler-angle rates and the command.

        Call :meth:`advance` with the torque actually applied before the next command.
        """
        self.angles = self._unwrap(angles)
        cmd = self.angles + wrap_angle(angle_cmd - self.angles)
        ref, ref_rate, ref_accel = self.hod.step(dt, cmd)
        self.f_hat = self.observer.estimate(self.angles, rates)
        u = mcpcc_second_order(
            self.k1, self.k2, ref - self.angles, ref_rate - rates, ref_accel, self.f_hat, self.b
        )
        return u

    def advance(self, dt: float, rates: Vec, applied_torque: Vec) -> None:
        """Move the observer with the torque the mixer actually produced."""
        self.observer.advance(dt, self.angles, rates, self.b * applied_torque)
