"""PX4 SITL in a mocap lab: its ground truth made into mocap (projection, quantisation
filter) and the parameters it starts with."""

import math

import numpy as np
import pytest

from labspec.lab_params import VISION_LAB, qgc_parameter_file
from sim_bridge.px4_lab import SIH_IMU, lab_parameters
from sim_bridge.px4_truth import EARTH_RADIUS, GeodeticOrigin, QuantisedPositionFilter

ORIGIN = GeodeticOrigin()


def test_the_projection_is_pxs_own_near_the_origin():
    """1e-7° of latitude is R π/180 1e-7 m north; of longitude, that times cos φ east."""
    step = EARTH_RADIUS * math.radians(1e-7)
    north = ORIGIN.to_ned(ORIGIN.lat_deg + 1e-7, ORIGIN.lon_deg, ORIGIN.alt_m)
    east = ORIGIN.to_ned(ORIGIN.lat_deg, ORIGIN.lon_deg + 1e-7, ORIGIN.alt_m + 1.0)
    np.testing.assert_allclose(north, [step, 0.0, 0.0], atol=1e-9)
    assert east[1] == pytest.approx(step * math.cos(math.radians(ORIGIN.lat_deg)), rel=1e-6)
    assert east[2] == pytest.approx(-1.0)  # 1 m higher is 1 m up (NED)


def test_the_filter_takes_out_the_centimetre_steps_without_lag():
    """A 0.5 m/s circle sampled at 236 Hz through HIL_STATE_QUATERNION's quantisation
    (1e-7° position, 1 cm/s velocity): the raw positions are off by up to half a step,
    the filtered ones by a fraction of a millimetre, and not late."""
    step = EARTH_RADIUS * math.radians(1e-7)
    t = np.arange(0.0, 20.0, 1 / 236)
    truth = np.stack([np.cos(0.5 * t), np.sin(0.5 * t), np.full_like(t, -1.0)], axis=1)
    velocity = np.stack([-0.5 * np.sin(0.5 * t), 0.5 * np.cos(0.5 * t), 0 * t], axis=1)
    quantised = np.round(truth / step) * step
    coarse_velocity = np.round(velocity * 100) / 100
    f = QuantisedPositionFilter()
    samples = zip(t, quantised, coarse_velocity, strict=True)
    smooth = np.array([f.update(ti, p, v) for ti, p, v in samples])
    settled = t > 2.0
    raw_error = np.abs(quantised - truth)[settled, :2]
    error = np.abs(smooth - truth)[settled, :2]
    assert raw_error.max() > 0.4 * step
    assert np.sqrt(np.mean(error**2)) < 0.1 * step
    assert error.max() < 0.4 * step


def test_the_filter_restarts_after_a_gap_or_a_backward_step():
    f = QuantisedPositionFilter(max_gap=0.25)
    f.update(0.0, np.zeros(3), np.zeros(3))
    assert np.allclose(f.update(1.0, np.ones(3), np.zeros(3)), 1.0)  # a 1 s gap: start over
    assert np.allclose(f.update(0.5, np.full(3, 2.0), np.zeros(3)), 2.0)  # time went back


def test_the_lab_parameters_are_a_qgc_parameter_file():
    text = qgc_parameter_file(system_id=3)
    rows = [line.split("\t") for line in text.splitlines() if not line.startswith("#")]
    assert {r[2] for r in rows} == {p.name for p in VISION_LAB}
    for row in rows:
        parameter = next(p for p in VISION_LAB if p.name == row[2])
        assert row[0] == "3" and row[4] == ("6" if parameter.integer else "9")
        assert float(row[3]) == pytest.approx(parameter.value)


def test_ekf2_is_told_the_noise_of_sihs_imu():
    """SIH's worst axes, 1.7 m/s² and 0.14 rad/s per 250 Hz sample, over EKF2's 10 ms step
    (the accelerometer's capped at PX4's maximum, 1.0); a user's --param still wins."""
    per_step = math.sqrt(0.004 / 0.010)
    assert SIH_IMU["EKF2_ACC_NOISE"] == pytest.approx(min(1.7 * per_step, 1.0))
    assert SIH_IMU["EKF2_GYR_NOISE"] == pytest.approx(0.14 * per_step, abs=0.002)
    assert lab_parameters(vision=False)["EKF2_ACC_NOISE"] == SIH_IMU["EKF2_ACC_NOISE"]
    chosen = lab_parameters({"EKF2_GYR_NOISE": 0.05})
    assert chosen["EKF2_GYR_NOISE"] == 0.05 and chosen["EKF2_EV_CTRL"] == 15
