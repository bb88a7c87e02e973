"""The latency floor's in-process pose work runs the real ground-side pieces."""

import math

from groundctl.bench.latency import (
    POSE_PERIOD,
    LatencyReport,
    Percentiles,
    format_latency,
    pose_work,
)


def test_pose_work_times_every_pose_and_the_floor_table_shows_both_readings():
    warm = pose_work(POSE_PERIOD, asleep=False, count=40)
    asleep = pose_work(POSE_PERIOD, asleep=True, count=40)
    for p in (warm, asleep):
        assert p.samples == 40
        assert 0.0 < p.p50_ms <= p.p99_ms <= p.max_ms and math.isfinite(p.max_ms)
    none = Percentiles.of([])
    table = format_latency(LatencyReport(none, none, none, none, warm, asleep, []))
    assert f"| {warm.p50_ms:.3f} |" in table and f"| {asleep.p50_ms:.3f} |" in table
    assert "back to back" in table and "after a pose period (8.3 ms) asleep" in table
