"""Fixed-step integrators for the plant models."""

from __future__ import annotations

from collections.abc import Callable

from groundctl.control.types import Vec

Derivative = Callable[[float, Vec], Vec]


def rk4_step(derivative: Derivative, t: float, y: Vec, dt: float) -> Vec:
    """One classical Runge–Kutta step of ``ẏ = derivative(t, y)``."""
    k1 = derivative(t, y)
    k2 = derivative(t + dt / 2, y + dt / 2 * k1)
    k3 = derivative(t + dt / 2, y + dt / 2 * k2)
    k4 = derivative(t + dt, y + dt * k3)
    result: Vec = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return result
