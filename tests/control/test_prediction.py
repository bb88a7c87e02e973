"""Predicted tracking through the stability check's loop model: its attitude loop is the
exact one (against :func:`groundctl.control.attitude_loop.simulate`), the ideal loop
leaves the paper's design-model error (none, to the step's discretisation), and every
lag the loop adds costs tracking."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from groundctl.bench.design_model import circle
from groundctl.control.attitude_loop import IDEAL, AttitudeLoopModel, simulate
from groundctl.control.prediction import LoopChannel, predict
from groundctl.control.registry import make_config
from groundctl.control.stability import MeasurementPath, Plant
from groundctl.control.types import KnownModel, Reference

MODEL = KnownModel(mass=2.0, max_thrust=40.0)
EXACT = MeasurementPath(1000.0, 0.0, 0.0, differentiated=False)
SECOND_ORDER = AttitudeLoopModel(
    order=2, delay=0.04, natural_frequency=8.6, damping=0.74, gain=0.88,
    thrust_time_constant=0.044, thrust_delay=0.002,
)  # fmt: skip


class Circle:
    duration = 30.0

    def at(self, t: float) -> Reference:
        return circle(t)


@pytest.mark.parametrize("tilt", [True, False])
def test_the_attitude_loop_is_the_exact_one(tilt: bool) -> None:
    dt = 0.0025
    t = np.arange(400) * dt
    command = np.where(t >= 0.1, 0.1, 0.0) + 0.05 * np.sin(7.0 * t)
    lag = LoopChannel(SECOND_ORDER, dt, tilt, float(command[0]))
    stepped = [float(lag.x[0])] + [lag.step(float(c)) for c in command[:-1]]
    exact = simulate(SECOND_ORDER, t, command, tilt=tilt)
    np.testing.assert_allclose(stepped, exact, atol=1e-9)


def test_the_ideal_loop_leaves_no_error_and_every_lag_costs_tracking() -> None:
    config = make_config("cfo-mcpcc")
    errors = []
    for delay in (0.0, 0.02, 0.04, 0.06):
        loop = dataclasses.replace(IDEAL, delay=delay)
        plant = Plant(MODEL, loop, 100.0, EXACT, None)
        errors.append(predict("cfo-mcpcc", config, plant, Circle(), (10.0, 30.0)).rmse)
    assert errors[0] < 1e-3  # the design model (eq. 1): the observer leaves nothing
    assert all(b > a * 1.2 for a, b in itertools.pairwise(errors)), errors
