"""The guard's decisions and the flight log, without a vehicle."""

import math
import time

import numpy as np
import pytest

from groundctl.cli import main
from groundctl.control.rotations import quat_from_euler
from groundctl.flight.guard import guard_reason
from groundctl.logs.metrics import flight_metrics, tracking_metrics
from groundctl.logs.writer import TICK_COLUMNS, FlightLog, read_ticks
from groundctl.mission.schema import GuardLimits
from groundctl.mocap.source import PoseSample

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
        ({"roll": math.radians(50)}, 0.0, 120.0, "tilt 50.0° above 40°"),
        ({"position": (0.0, 0.0, 0.7)}, 0.0, 120.0, "geofence"),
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


def test_guard_messages_print_plain_numbers():
    result = guard_reason(LIMITS, sample(position=(6.0, 0.25, -1.0)), 100.0, 0.0, 120.0)
    assert result is not None and "position [6, 0.25, -1] outside [" in result
    assert "np." not in result and "float64" not in result


def test_guard_link_loss_and_the_telemetry_rate_window():
    lost = guard_reason(LIMITS, sample(), 100.0, 0.0, 120.0, link_age=1.5)
    assert lost is not None and lost.startswith("link lost")
    # LOCAL_POSITION_NED at 30 Hz is fine as a pose source, far too slow for mocap
    assert guard_reason(LIMITS, sample(), 100.0, 0.0, 30.0) is not None
    window = LIMITS.telemetry_rate_window
    assert guard_reason(LIMITS, sample(), 100.0, 0.0, 30.0, rate_window=window) is None


def test_flight_log_is_readable_up_to_a_crash_and_metrics_recompute(tmp_path):
    log = FlightLog(tmp_path, "t")
    rng = np.random.default_rng(0)
    rows = []
    for k in range(200):
        row = [float(v) for v in rng.normal(size=len(TICK_COLUMNS) - 1)]  # + logged_at
        row[0] = k * 0.01
        log.tick(row)
        rows.append(row)
    log.event("GUARD: test")
    # a crash mid-row: the partial line is skipped, the rest is intact, even when the
    # cut falls in the last field (every column there, the last one short)
    log._ticks.write(",".join(["1.0"] * len(TICK_COLUMNS))[:-1])
    log._ticks.flush()
    ticks = read_ticks(log.folder)
    assert len(ticks["t"]) == 200
    assert "GUARD: test" in (log.folder / "events.log").read_text()
    column = {name: i for i, name in enumerate(TICK_COLUMNS)}
    expected = np.array(rows)
    position = expected[:, [column["x"], column["y"], column["z"]]]
    reference = expected[:, [column["ref_x"], column["ref_y"], column["ref_z"]]]
    error = position - reference
    t = np.array(ticks["t"])
    p = np.column_stack([ticks["x"], ticks["y"], ticks["z"]])
    r = np.column_stack([ticks["ref_x"], ticks["ref_y"], ticks["ref_z"]])
    metrics = tracking_metrics(t, p, r, (0.0, 10.0))
    assert metrics["rmse_m"] == pytest.approx(
        math.sqrt(np.mean(np.sum(error**2, axis=1))), rel=1e-4
    )
    assert metrics["max_err_m"] == pytest.approx(list(np.max(np.abs(error), axis=0)), rel=1e-4)
    log.close()


HOVER = '[[segment]]\ntype = "hover"\nduration = 1\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[controller]\nname = "lqr"\n' + HOVER,
            "bad.toml:2: controller.name: unknown controller 'lqr'",
        ),
        ("[mission\nname = 1\n" + HOVER, "bad.toml: not valid TOML"),
        ("[mission]\ncolour = 1\n" + HOVER, "bad.toml:2: mission.colour: unknown field"),
        (
            '[[segment]]\ntype = "circle"\nradius = 0.5\nspeed = 3.0\n',
            "bad.toml:4: segment.speed: infeasible speed 3 m/s",
        ),
        (HOVER + "[[disturbance]]\nat = 2\nfan = 40\n", "disturbance.fan: must be in [0, 15]"),
    ],
)
def test_fly_rejects_a_bad_mission_before_connecting(tmp_path, capsys, text, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    began = time.monotonic()
    assert main(["fly", str(bad), "--sim", "--log-dir", str(tmp_path / "logs")]) == 2
    assert time.monotonic() - began < 5  # no sim was started, nothing armed
    assert message in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()  # no flight folder either


def test_flight_metrics_score_the_window_and_time_the_loop():
    n = 1000
    ticks = {name: np.zeros(n) for name in TICK_COLUMNS}
    ticks["t"] = np.arange(n) * 0.01
    ticks["x"] = np.where(ticks["t"] < 5.0, 1.0, 0.1)  # 1 m off before t = 5, 0.1 m after
    ticks["tick_late"] = np.where(np.arange(n) % 100 == 0, 0.05, 0.001)
    ticks["guard_tripped"][-1] = 1.0
    ticks["x"][-1] = 50.0  # the tripping tick carries no setpoint: not scored
    metrics = flight_metrics(ticks, (5.0, 20.0), 0.01)
    assert metrics["rmse_m"] == pytest.approx(0.1)
    assert metrics["max_err_m"] == pytest.approx([0.1, 0.0, 0.0])
    assert metrics["ticks"] == n - 1
    assert metrics["loop_overruns"] == 10
    assert metrics["loop_late_p50_ms"] == pytest.approx(1.0)
    assert metrics["loop_late_max_ms"] == pytest.approx(50.0)


def test_flight_metrics_time_the_way_from_pose_to_vehicle():
    n = 200
    ticks = {name: np.zeros(n) for name in TICK_COLUMNS}
    ticks["t"] = np.arange(n) * 0.01
    ticks["pose_arrival"] = 5000.0 + ticks["t"]
    ticks["setpoint_handoff"] = ticks["pose_arrival"] + np.where(np.arange(n) < 150, 2e-4, 8e-4)
    ticks["vehicle_received"] = ticks["setpoint_handoff"] + 1e-4
    ticks["vehicle_received"][::2] = np.nan  # receipts lost (or a real vehicle's none)
    ticks["guard_tripped"][-1] = 1.0
    ticks["setpoint_handoff"][-1] = ticks["pose_arrival"][-1] + 1.0  # not a flown tick
    metrics = flight_metrics(ticks, (0.0, 2.0), 0.01)
    assert metrics["mocap_to_setpoint_p50_ms"] == pytest.approx(0.2)
    assert metrics["mocap_to_setpoint_p99_ms"] == pytest.approx(0.8)
    assert metrics["setpoint_to_vehicle_p50_ms"] == pytest.approx(0.1)
    assert metrics["setpoints_received"] == 99
    without = {k: v for k, v in ticks.items() if k not in ("pose_arrival", "vehicle_received")}
    assert math.isnan(flight_metrics(without, (0.0, 2.0), 0.01)["mocap_to_setpoint_p50_ms"])
