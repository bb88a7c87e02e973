"""Flights on the paper's design model (eq. 1, ideal attitude loop): every controller on
the same plant, disturbance and reference, with the controller's step timed alone."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from groundctl.control.registry import controller_spec, make_controller
from groundctl.control.types import KnownModel, OuterLoopOutput, Reference, Vec
from labspec.vehicle import PRESETS
from sim_bridge.dynamics.paper_plants import Disturbance, TranslationalPlant

STANDARD_VEHICLE: KnownModel = PRESETS["standard"].known_model()
"""The paper's standard vehicle (Table 1) as the simulator builds it (hover at 54 %)."""

STEADY_WIND = np.array([1.5, -1.0, -0.8])
"""A steady disturbance acceleration (m/s²): wind force on x/y and a lift change on z."""


def circle(t: float, radius: float = 1.0, rate: float = 0.5, altitude: float = 1.0) -> Reference:
    """A horizontal circle in NED at ``altitude`` m, starting at ``(radius, 0)``."""
    c, s = math.cos(rate * t), math.sin(rate * t)
    return Reference(
        np.array([radius * c, radius * s, -altitude]),
        np.array([-radius * rate * s, radius * rate * c, 0.0]),
        np.array([-radius * rate**2 * c, -radius * rate**2 * s, 0.0]),
    )


@dataclass(frozen=True)
class DesignModelFlight:
    """Position errors (plant − reference, NED), controller outputs and step times."""

    dt: float
    errors: Vec
    outputs: list[OuterLoopOutput]
    step_ns: npt.NDArray[np.int64]

    def rmse(self, skip_fraction: float = 0.5) -> float:
        """3-D RMSE over the flight after ``skip_fraction`` of it (the start transient)."""
        tail = self.errors[int(len(self.errors) * skip_fraction) :]
        return math.sqrt(float(np.mean(np.sum(tail**2, axis=1))))


def fly_design_model(
    name: str,
    duration: float,
    disturbance: Disturbance,
    reference_at: Callable[[float], Reference],
    model: KnownModel = STANDARD_VEHICLE,
    config: Any = None,
) -> DesignModelFlight:
    """Fly controller ``name`` (its published ``config`` unless given) at its registered
    rate for ``duration`` seconds."""
    dt = 1.0 / controller_spec(name).rate_hz
    controller = make_controller(name, model, config=config)
    start = reference_at(0.0)
    plant = TranslationalPlant(model, disturbance, position=start.position.copy())
    controller.reset(plant.state(), start)
    steps = round(duration / dt)
    errors = np.empty((steps, 3))
    step_ns = np.empty(steps, dtype=np.int64)
    outputs = []
    for n in range(steps):
        state, reference = plant.state(), reference_at(n * dt)
        begin = time.perf_counter_ns()
        out = controller.step(dt, state, reference)
        step_ns[n] = time.perf_counter_ns() - begin
        plant.step(dt, out.setpoint)
        errors[n] = plant.state().position - reference_at((n + 1) * dt).position
        outputs.append(out)
    return DesignModelFlight(dt, errors, outputs, step_ns)
