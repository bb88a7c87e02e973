"""The vehicle's attitude loop as the outer loop sees it: the tilt it realises for a tilt
setpoint, and the thrust it realises for a thrust setpoint (DESIGN 3.2.4).

The outer loop's plant is ``v̇ = f + b u_realised`` with ``u_realised = A(s) u_commanded``.
A real autopilot's ``A(s)`` is anything but ideal: PX4's attitude P (MC_ROLL_P 4) over its
rate PID lags an offboard attitude setpoint by ~0.25 s. This model — a delay and a first-
or second-order lag, fitted by ``groundctl identify`` — is what the stability check
(:mod:`groundctl.control.stability`) judges every outer controller against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from groundctl.control.types import ConfigError, Vec

Complex = npt.NDArray[np.complex128]


@dataclass(frozen=True)
class AttitudeLoopModel:
    """``A(s) = K e^{−τs}/(1 + T s)`` (``order`` 1) or
    ``K ω_n² e^{−τs}/(s² + 2ζω_n s + ω_n²)`` (``order`` 2) from tilt setpoint to tilt; the
    thrust loop ``e^{−τ_T s}/(1 + T_T s)``. Times in s, ``ω_n`` in rad/s."""

    order: int = 1
    delay: float = 0.0
    time_constant: float = 0.0
    """Order 1: ``T``; 0 with ``delay`` 0 is an ideal attitude loop (the design model)."""
    natural_frequency: float = 0.0
    """Order 2: ``ω_n``."""
    damping: float = 0.0
    """Order 2: ``ζ``."""
    gain: float = 1.0
    thrust_time_constant: float = 0.0
    thrust_delay: float = 0.0

    def __post_init__(self) -> None:
        if self.order not in (1, 2):
            raise ConfigError(f"attitude loop order must be 1 or 2, got {self.order!r}")
        for name in ("delay", "time_constant", "thrust_time_constant", "thrust_delay"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 5.0):
                raise ConfigError(f"attitude loop {name} must be in [0, 5] s, got {value!r}")
        if not (math.isfinite(self.gain) and 0.05 <= self.gain <= 20.0):
            raise ConfigError(f"attitude loop gain must be in [0.05, 20], got {self.gain!r}")
        if self.order == 2:
            if not (math.isfinite(self.natural_frequency) and self.natural_frequency >= 0.1):
                raise ConfigError(
                    f"attitude loop natural_frequency must be >= 0.1 rad/s, "
                    f"got {self.natural_frequency!r}"
                )
            if not (math.isfinite(self.damping) and 0.02 <= self.damping <= 10.0):
                raise ConfigError(
                    f"attitude loop damping must be in [0.02, 10], got {self.damping!r}"
                )

    def tilt_response(self, omega: npt.ArrayLike) -> Complex:
        """``A(jω)`` at angular frequencies ``omega`` (rad/s)."""
        s: Complex = 1j * np.asarray(omega, dtype=np.complex128)
        denominator: Complex = 1.0 + self.time_constant * s
        if self.order == 2:
            wn, zeta = self.natural_frequency, self.damping
            denominator = (s * s + 2.0 * zeta * wn * s + wn**2) / wn**2
        return np.asarray(self.gain * np.exp(-self.delay * s) / denominator, dtype=np.complex128)

    def thrust_response(self, omega: npt.ArrayLike) -> Complex:
        """Realised over commanded thrust at angular frequencies ``omega`` (rad/s)."""
        s = 1j * np.asarray(omega, dtype=np.float64)
        response = np.exp(-self.thrust_delay * s) / (1.0 + self.thrust_time_constant * s)
        return np.asarray(response, dtype=np.complex128)

    def equivalent_lag(self, frequency_hz: float) -> float:
        """s: the tilt response's phase lag at ``frequency_hz`` as a time delay."""
        omega = 2.0 * math.pi * frequency_hz
        phase = float(np.unwrap(np.angle(self.tilt_response([1e-3, omega])))[-1])
        return -phase / omega

    def describe(self) -> str:
        if self.order == 1:
            shape = f"first order, T {self.time_constant * 1e3:.0f} ms"
        else:
            shape = f"second order, ω_n {self.natural_frequency:.2f} rad/s, ζ {self.damping:.2f}"
        return (
            f"{shape}, delay {self.delay * 1e3:.0f} ms, gain {self.gain:.2f} "
            f"(lag {self.equivalent_lag(0.85) * 1e3:.0f} ms at 0.85 Hz); thrust "
            f"T {self.thrust_time_constant * 1e3:.0f} ms, delay {self.thrust_delay * 1e3:.0f} ms"
        )


IDEAL = AttitudeLoopModel()
"""The paper's design assumption (eq. 1): the attitude is what was commanded."""


def _first_order_step(state: float, target: float, time_constant: float, dt: float) -> float:
    if time_constant <= 0.0:
        return target
    return target + (state - target) * math.exp(-dt / time_constant)


def simulate(model: AttitudeLoopModel, t: Vec, command: Vec, tilt: bool = True) -> Vec:
    """The realised response at times ``t`` (uniform or not) to ``command`` held between
    samples (zero-order hold, as a setpoint stream is): the tilt loop, or with
    ``tilt=False`` the thrust loop. Exact discretisation of the rational part per
    interval; the delay shifts the held command in time. Starts at rest on
    ``command[0]``."""
    t = np.asarray(t, dtype=np.float64)
    u = np.asarray(command, dtype=np.float64)
    delay = model.delay if tilt else model.thrust_delay
    index = np.searchsorted(t, t - delay, side="right") - 1
    held = u[np.clip(index, 0, None)]  # the command in force τ s earlier (ZOH)
    out = np.empty_like(u)
    if not tilt or model.order == 1:
        tau = model.time_constant if tilt else model.thrust_time_constant
        gain = model.gain if tilt else 1.0
        y = gain * u[0]
        out[0] = y
        for k in range(1, len(t)):
            y = _first_order_step(y, gain * held[k - 1], tau, t[k] - t[k - 1])
            out[k] = y
        return out
    # second order: x = (y, ẏ), ẍ = ω²(K u − y) − 2ζω ẏ, exact per step via eigenvalues
    wn, zeta = model.natural_frequency, model.damping
    a = np.array([[0.0, 1.0], [-(wn**2), -2.0 * zeta * wn]])
    from scipy.linalg import expm

    cache: dict[float, tuple[Vec, Vec]] = {}
    x = np.array([model.gain * u[0], 0.0])
    out[0] = x[0]
    for k in range(1, len(t)):
        dt = round(float(t[k] - t[k - 1]), 9)
        if dt not in cache:
            phi = expm(a * dt)
            gamma = np.linalg.solve(a, (phi - np.eye(2)) @ np.array([0.0, wn**2]))
            cache[dt] = (phi, gamma)
        phi, gamma = cache[dt]
        x = phi @ x + gamma * (model.gain * held[k - 1])
        out[k] = x[0]
    return out
