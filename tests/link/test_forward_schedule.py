"""The mocap forwarding schedule on exact arrival times."""

from __future__ import annotations

import numpy as np
import pytest

from groundctl.link.forward_schedule import ForwardSchedule


def sent_times(rate_hz: float, arrivals: np.ndarray) -> np.ndarray:
    schedule = ForwardSchedule(rate_hz)
    return np.array([t for t in arrivals if schedule.take(float(t))])


@pytest.mark.parametrize("mocap_hz", [100.0, 120.0, 240.0, 360.0])
def test_a_faster_mocap_is_forwarded_at_the_mean_rate(mocap_hz: float) -> None:
    arrivals = np.arange(0.0, 10.0, 1.0 / mocap_hz)
    sent = sent_times(50.0, arrivals)
    assert len(sent) == pytest.approx(500, abs=1)  # 10 s at 50 Hz
    gaps = np.diff(sent)
    assert gaps.min() >= 0.75 / 50.0 - 1e-9  # never more than a quarter period early
    assert gaps.max() <= 1.0 / 50.0 + 1.0 / mocap_hz + 1e-9  # at worst one frame late


def test_120_hz_frames_alternate_16_7_and_25_ms() -> None:
    arrivals = np.arange(0.0, 1.0, 1.0 / 120.0)
    gaps = np.round(np.diff(sent_times(50.0, arrivals)) * 120.0).astype(int)
    assert set(gaps.tolist()) == {2, 3}  # frames: 2 × 8.33 ms or 3 × 8.33 ms
    assert gaps.mean() == pytest.approx(2.4, abs=0.05)  # 120 / 50


def test_a_jittery_50_hz_mocap_is_forwarded_frame_by_frame() -> None:
    rng = np.random.default_rng(7)
    arrivals = np.arange(0.0, 10.0, 0.02) + rng.uniform(-0.002, 0.002, 500)
    assert len(sent_times(50.0, arrivals)) == 500


def test_a_slower_mocap_is_forwarded_frame_by_frame() -> None:
    arrivals = np.arange(0.0, 10.0, 1.0 / 30.0)
    assert len(sent_times(50.0, arrivals)) == len(arrivals)


def test_a_sample_is_sent_once_and_a_stall_is_not_made_up() -> None:
    schedule = ForwardSchedule(50.0)
    assert schedule.take(0.0)
    assert not schedule.take(0.0)  # the same sample polled again
    assert not schedule.take(0.010)  # half a period on
    assert schedule.take(0.020)
    # a 200 ms stall: the next sample goes, then the rate resumes from it, no burst
    assert schedule.take(0.220)
    assert not schedule.take(0.225)
    assert not schedule.take(0.230)
    assert schedule.take(0.240)


@pytest.mark.parametrize("rate", [0.0, -5.0, float("nan"), float("inf")])
def test_a_bad_rate_is_refused(rate: float) -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        ForwardSchedule(rate)
