"""The bench's lost-control verdict names the earliest event, with its time."""

import math
from types import SimpleNamespace

import numpy as np

from groundctl.bench.paper import lost_control
from groundctl.mission.schema import GuardLimits

GUARD = GuardLimits()
WINDOW = (1.0, 9.0)


def flight(tilt_from=None, outside_from=None, landed_from=None, nan_from=None):
    """A 10 s log at 10 ms hovering 1 m up, with events switched on at given times."""
    t = np.arange(0.0, 10.0, 0.01)
    position = np.tile([0.0, 0.0, -1.0], (len(t), 1))
    euler = np.zeros((len(t), 3))
    landed = np.zeros(len(t), dtype=bool)
    if tilt_from is not None:
        euler[t >= tilt_from, 1] = math.radians(60.0)
    if outside_from is not None:
        position[t >= outside_from, 0] = 7.0
    if landed_from is not None:
        landed[t >= landed_from] = True
        position[t >= landed_from, 2] = 0.0
    if nan_from is not None:
        position[t >= nan_from] = np.nan
    return SimpleNamespace(t=t, position=position, euler=euler, landed=landed)


def test_a_clean_flight_keeps_control():
    assert lost_control(flight(), GUARD, WINDOW) is None


def test_the_tilt_that_came_first_is_named_not_the_later_geofence():
    """Issue 15's case: tilt exceeded early, the vehicle left the fence much later."""
    assert lost_control(flight(tilt_from=1.0, outside_from=8.0), GUARD, WINDOW) == (
        "tilt 60° at t = 1.0 s"
    )


def test_the_geofence_that_came_first_is_named():
    assert lost_control(flight(tilt_from=6.0, outside_from=2.5), GUARD, WINDOW) == (
        "geofence at t = 2.5 s"
    )


def test_a_crash_inside_the_window_and_a_later_divergence():
    assert lost_control(flight(landed_from=4.0, nan_from=7.0), GUARD, WINDOW) == (
        "crashed at t = 4.0 s"
    )
    assert lost_control(flight(nan_from=3.0, tilt_from=5.0), GUARD, WINDOW) == (
        "diverged (non-finite state) at t = 3.0 s"
    )


def test_landing_after_the_window_is_not_a_crash():
    assert lost_control(flight(landed_from=9.5), GUARD, WINDOW) is None
