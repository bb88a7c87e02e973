"""The guard's decisions and the flight log, without a vehicle."""

import math
import time

import numpy as np
import pytest

from groundctl.cli import main
from groundctl.control.rotations import quat_from_euler
from groundctl.logs.metrics import tracking_metrics
from groundctl.logs.writer import TICK_COLUMNS, FlightLog, read_ticks
from groundctl.mission.schema import GuardLimits
from groundctl.mocap.source import PoseSample
from groundctl.runtime.flight import guard_reason

LIMITS = GuardLimits()


def sample(position=(0.0, 0.0, -1.0), roll=0.0, age=0.01, now=100.0):
    return PoseSample(
        "vehicle", np.array(position), quat_from_euler(roll, 0.0, 0.0), np.zeros(3), True, now - age
    )


@pytest.mark.parametrize(
    ("kwargs", "late", "rate", "reason"),
    [
        ({}, 0.0, 120.0, None),
        ({"age": 0.5}, 0.0, 120.0, "mocap stale"),
        ({}, 0.0, 20.0, "mocap rate 20 Hz outside"),
        ({"position": (6.0, 0.0, -1.0)}, 0.0, 120.0, "geofence"),
        ({"position": (0.0, 0.0, -4.2)}, 0.0, 120.0, "geofence"),
        ({"roll": math.radians(50)}, 0.0, 120.0, "tilt 50°"),
        ({}, 0.5, 120.0, "control loop 500 ms late"),
    ],
)
def test_guard_reasons(kwargs, late, rate, reason):
    result = guard_reason(LIMITS, sample(**kwargs), 100.0, late, rate)
    if reason is None:
        assert result is None
    else:
        assert result is not None and reason in result
    assert guard_reason(LIMITS, None, 100.0, 0.0, 120.0) == "no mocap sample"


def test_flight_log_is_readable_up_to_a_crash_and_metrics_recompute(tmp_path):
    log = FlightLog(tmp_path, "t")
    rng = np.random.default_rng(0)
    rows = []
    for k in range(200):
        row = [float(v) for v in rng.normal(size=len(TICK_COLUMNS))]
        row[0] = k * 0.01
        log.tick(row)
        rows.append(row)
    log.event("GUARD: test")
    # a crash mid-row: the partial line is skipped, the rest is intact
    log._ticks.write("1.0,2.0,3")
    log._ticks.flush()
    ticks = read_ticks(log.folder)
    assert len(ticks["t"]) == 200
    assert "GUARD: test" in (log.folder / "events.log").read_text()
    t = np.array(ticks["t"])
    p = np.column_stack([ticks["x"], ticks["y"], ticks["z"]])
    r = np.column_stack([ticks["ref_x"], ticks["ref_y"], ticks["ref_z"]])
    metrics = tracking_metrics(t, p, r, (0.0, 10.0))
    expected = np.array(rows)
    error = expected[:, 2:5] - expected[:, 11:14]
    assert metrics["rmse_m"] == pytest.approx(
        math.sqrt(np.mean(np.sum(error**2, axis=1))), rel=1e-4
    )
    assert metrics["max_err_m"] == pytest.approx(list(np.max(np.abs(error), axis=0)), rel=1e-4)
    log.close()


def test_fly_rejects_a_bad_mission_before_connecting(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[controller]\nname = "lqr"\n[[segment]]\ntype = "hover"\nduration = 1\n')
    began = time.monotonic()
    assert main(["fly", str(bad), "--sim"]) == 2
    assert time.monotonic() - began < 5  # no sim was started, nothing armed
    assert "bad.toml:2: controller.name: unknown controller 'lqr'" in capsys.readouterr().err
