"""lab-check's analysis against poses made with a known set-up: the operator's turn by
hand (sim-bridge's), seen through a mocap whose rigid body is turned on the vehicle, whose
world is turned from north, and whose frames arrive late."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from groundctl.cli import mocap_frame
from groundctl.control.rotations import quat_from_euler, rotation_from_quat
from groundctl.mocap.alignment import (
    body_alignment,
    delay,
    magnetic_heading,
    tilt_deg,
    world_heading,
)
from labspec.frames import FrameConvention
from sim_bridge.disturbances.hand import HandMotion

HAND = HandMotion(start=1.0, yaw=math.radians(30.0))
TIMES = np.arange(0.0, 20.0, 1 / 120)
TRUTH = [HAND.attitude(t) for t in TIMES]


def seen(truth: list, streamed: FrameConvention) -> list:
    """The attitudes groundctl reads (default convention) from a mocap set up as ``streamed``."""
    read = FrameConvention()
    return [read.to_ned(*streamed.from_ned(np.zeros(3), q))[1] for q in truth]


@pytest.mark.parametrize("body_yaw", [90.0, -35.0, 0.0])
def test_a_rigid_body_turned_on_the_vehicle_is_found_by_the_turn(body_yaw: float) -> None:
    align = quat_from_euler(0.0, 0.0, math.radians(body_yaw))
    mocap = seen(TRUTH, FrameConvention(body_alignment=tuple(align)))
    found = body_alignment(mocap, TRUTH)
    assert found is not None and found.residual_deg < 0.1
    roll, pitch, yaw = found.euler_deg
    assert abs(roll) < 0.1 and abs(pitch) < 0.1 and yaw == pytest.approx(body_yaw, abs=0.1)
    # the option lab-check prints, read back as groundctl fly reads it, undoes the turn
    options = argparse.Namespace(mocap_frame="motive-y-up", mocap_yaw=0.0, mocap_body_yaw=yaw)
    fixed, streamed = mocap_frame(options), FrameConvention(body_alignment=tuple(align))
    for truth in TRUTH[::100]:
        _, q = fixed.to_ned(*streamed.from_ned(np.zeros(3), truth))
        np.testing.assert_allclose(rotation_from_quat(q), rotation_from_quat(truth), atol=1e-3)


def test_no_turn_no_alignment() -> None:
    still = [HAND.attitude(0.0)] * 500
    assert body_alignment(still, still) is None


@pytest.mark.parametrize("late", [0.005, 0.045, 0.12])
def test_the_mocaps_lag_behind_the_vehicles_own_attitude(late: float) -> None:
    tilts = np.array([tilt_deg(q) for q in TRUTH])
    imu_times = np.arange(0.0, 20.0, 1 / 250)
    imu_tilts = np.array([tilt_deg(HAND.attitude(t)) for t in imu_times])
    found = delay(TIMES + late, tilts, imu_times, imu_tilts)
    assert found is not None and found.correlation > 0.99
    assert found.seconds == pytest.approx(late, abs=0.002)
    still = np.zeros(len(TIMES))
    assert delay(TIMES, still, imu_times, np.zeros(len(imu_times))) is None


@pytest.mark.parametrize(("world_yaw", "declination"), [(90.0, 0.0), (-20.0, 2.5), (0.0, -3.0)])
def test_the_mocap_worlds_yaw_from_the_magnetometer(world_yaw: float, declination: float) -> None:
    true_north = np.array([0.21, 0.0, 0.43])  # the field in NED where declination is 0
    c, s = math.cos(math.radians(declination)), math.sin(math.radians(declination))
    field = np.array([c * true_north[0], s * true_north[0], true_north[2]])
    streamed = FrameConvention(yaw_offset=math.radians(world_yaw))
    mocap = seen(TRUTH, streamed)
    mocap_yaw = [math.degrees(e[2]) for e in map(_euler, mocap)]
    magnetic = [magnetic_heading(q, rotation_from_quat(q).T @ field) for q in TRUTH]
    found = world_heading(mocap_yaw, magnetic, declination)
    assert found.world_yaw_deg == pytest.approx(world_yaw, abs=0.01) and found.spread_deg < 0.01


def _euler(q):
    from groundctl.control.rotations import euler_from_quat

    return euler_from_quat(q)
