"""The Python API for scripted flights, and every script in examples/, flown in loopback
on sim-bridge through MAVSDK and the NatNet stream."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundctl.api import connect
from groundctl.mission.schema import MissionError
from groundctl.mission.trajectory import Move

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(600)


def test_the_example_script_flies_its_calls_as_one_logged_flight(tmp_path):
    done = subprocess.run(
        [sys.executable, "examples/scripted_flight.py", "--log-dir", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=400, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "completed: RMSE" in done.stdout
    (folder,) = tmp_path.iterdir()
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["completed"] and metrics["rmse_m"] < 0.03
    events = (folder / "events.log").read_text()
    assert "gates passed" in events and "trajectory complete: landing" in events


def test_a_segment_out_of_the_fence_is_refused_and_the_flight_goes_on_and_lands(tmp_path):
    """Leaving the block lands: the script does not call land()."""
    path = tmp_path / "out-and-back.csv"
    t = np.linspace(0.0, 4.0, 41)
    north = 0.5 * np.sin(np.pi * t / 4.0) ** 2
    path.write_text("t,north,east,down\n" + "\n".join(
        f"{a:.2f},{n:.6f},0,-1" for a, n in zip(t, north, strict=True)) + "\n")  # fmt: skip
    with connect(sim=True, mission=ROOT / "missions" / "circle.toml", log_dir=tmp_path) as drone:
        drone.takeoff(1.0)
        with pytest.raises(MissionError, match="leaves the guard's limits"):
            drone.goto(10.0, 0.0, -1.0)  # circle.toml's geofence is ±3 m
        drone.trajectory(path)
        drone.hover(0.5)
    result = drone.result
    assert result is not None and result.completed, drone.outcome
    assert drone.phase == "landed"
    assert result.metrics["rmse_m"] < 0.03
    assert drone.t > 4.0  # the file was flown after the refusal


def test_a_move_too_short_to_time_takes_no_time():
    """A transfer of float noise is no move (its quintic would command 10⁶ m/s²)."""
    move = Move.at_speed(np.zeros(3), np.array([1e-16, -2e-16, 0.0]), 0.5)
    assert move.duration == 0.0
    assert np.all(move.at(0.0).acceleration == 0.0)


def test_the_mavsdk_example_flies_sim_bridge(start_bridge, tmp_path):
    from tests.e2e.conftest import free_udp_port

    port = free_udp_port()
    start_bridge(api_port=port)
    done = subprocess.run(
        [sys.executable, "examples/mavsdk_session.py", f"udpin://127.0.0.1:{port}"],
        cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "autopilot:" in done.stdout


def test_the_mocap_latency_example_measures_the_path():
    done = subprocess.run(
        [sys.executable, "examples/mocap_latency.py", "120"],
        cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "120" in done.stdout
