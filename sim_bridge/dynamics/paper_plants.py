"""The paper's design models, for checking controllers against their own assumptions.

``TranslationalPlant`` is eq. (1): a point mass whose attitude follows the setpoint at
once (an ideal inner loop), thrust ``T = thrust · T_max`` along the body z axis, plus a
disturbance acceleration ``f_u(t)``. ``SecondOrderPlant`` is eq. (7) per axis:
``ÿ = f(t) + b u``. Inputs are held over a step (zero-order hold) and the state is
integrated with RK4 sub-steps, exact for the polynomial disturbances the tests use.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from groundctl.control.rotations import quat_from_euler, rotation_from_quat
from groundctl.control.types import AttitudeThrustSetpoint, KnownModel, Vec, VehicleState
from sim_bridge.dynamics.integrators import rk4_step

Disturbance = Callable[[float], Vec]


def no_disturbance(t: float) -> Vec:
    """Zero disturbance acceleration."""
    return np.zeros(3)


class TranslationalPlant:
    """Eq. (1) in NED: ``v̇ = g e3 − (T/m) R e3 + f_u(t)``, ``ṗ = v``."""

    def __init__(
        self,
        model: KnownModel,
        disturbance: Disturbance = no_disturbance,
        position: Vec | None = None,
        velocity: Vec | None = None,
        substeps: int = 4,
    ) -> None:
        self.model = model
        self.disturbance = disturbance
        self.t = 0.0
        self.y = np.concatenate(
            [
                np.zeros(3) if position is None else position,
                np.zeros(3) if velocity is None else velocity,
            ]
        )
        self.attitude = np.array([1.0, 0.0, 0.0, 0.0])
        self.substeps = substeps

    def state(self) -> VehicleState:
        """Exact state, as a perfect estimator would report it."""
        return VehicleState(self.y[:3].copy(), self.y[3:].copy(), self.attitude.copy())

    def step(self, dt: float, setpoint: AttitudeThrustSetpoint) -> None:
        """Hold ``setpoint`` for ``dt`` seconds."""
        self.attitude = quat_from_euler(setpoint.roll, setpoint.pitch, setpoint.yaw)
        body_z = rotation_from_quat(self.attitude)[:, 2]
        thrust_accel = -(setpoint.thrust * self.model.max_thrust / self.model.mass) * body_z
        thrust_accel[2] += self.model.gravity

        def derivative(t: float, y: Vec) -> Vec:
            return np.concatenate([y[3:], thrust_accel + self.disturbance(t)])

        h = dt / self.substeps
        for _ in range(self.substeps):
            self.y = rk4_step(derivative, self.t, self.y, h)
            self.t += h


class SecondOrderPlant:
    """Eq. (7) per axis: ``ÿ = f(t) + b u`` with state ``(y, ẏ)``."""

    def __init__(self, b: Vec, disturbance: Disturbance, y0: Vec, rate0: Vec) -> None:
        self.b = np.asarray(b, dtype=np.float64)
        self.disturbance = disturbance
        self.t = 0.0
        self.y = np.concatenate([y0, rate0]).astype(np.float64)
        self.n = len(y0)

    @property
    def position(self) -> Vec:
        result: Vec = self.y[: self.n].copy()
        return result

    @property
    def rate(self) -> Vec:
        result: Vec = self.y[self.n :].copy()
        return result

    def step(self, dt: float, u: Vec, substeps: int = 4) -> None:
        """Hold input ``u`` for ``dt`` seconds."""
        n = self.n

        def derivative(t: float, y: Vec) -> Vec:
            return np.concatenate([y[n:], self.disturbance(t) + self.b * u])

        h = dt / substeps
        for _ in range(substeps):
            self.y = rk4_step(derivative, self.t, self.y, h)
            self.t += h
