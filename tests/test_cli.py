"""The console scripts as a user runs them."""

import json
import subprocess
import sys

import pytest

from groundctl.cli import main


def test_bench_step_cost_reports_every_controller(tmp_path, capsys):
    out_file = tmp_path / "cost.json"
    assert main(["bench", "--step-cost", "--steps", "300", "--json", str(out_file)]) == 0
    table = capsys.readouterr().out
    rows = json.loads(out_file.read_text())["step_cost"]
    assert [r["controller"] for r in rows] == [
        "cfo-mcpcc",
        "ieso-mcpcc",
        "ladrc",
        "nladrc",
        "nlmpc",
        "px4-pid",
    ]
    for row in rows:
        assert row["steps"] == 300 and row["median_us"] > 0 and row["p99_us"] >= row["median_us"]
        assert row["controller"] in table


def test_bench_realtime_reports_each_case(tmp_path, capsys):
    out_file = tmp_path / "rtf.json"
    args = ["bench", "--realtime", "--duration", "1", "--repeats", "1", "--json", str(out_file)]
    assert main(args) == 0
    table = capsys.readouterr().out
    rows = json.loads(out_file.read_text())["realtime"]
    assert [r["case"] for r in rows][:3] == [
        "hover, cfo inner loop",
        "hover, ieso inner loop",
        "hover, px4 inner loop",
    ]
    for row in rows:
        assert row["sim_seconds"] == 1.0 and row["factor"] > 0
        assert row["factor"] == pytest.approx(row["sim_seconds"] / row["wall_seconds"])
        assert row["case"] in table
    assert rows[0]["physics_hz"] == 1000 and rows[0]["inner_hz"] == 500


def test_bench_without_a_measure_is_a_usage_error(capsys):
    assert main(["bench"]) == 2
    assert "--realtime" in capsys.readouterr().err


def test_demo_flies_the_selected_controllers(capsys):
    assert main(["demo", "--controllers", "cfo-mcpcc,ladrc", "--duration", "4"]) == 0
    out = capsys.readouterr().out
    assert "cfo-mcpcc" in out and "ladrc" in out and "nlmpc" not in out


def test_unknown_controller_is_a_clear_usage_error():
    result = subprocess.run(
        [sys.executable, "-m", "groundctl.cli", "demo", "--controllers", "cfo,ladrc"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert "unknown controller(s) cfo; known: cfo-mcpcc" in result.stderr


def test_sim_bridge_says_plainly_it_is_not_built_yet():
    result = subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli"], capture_output=True, text=True, check=False
    )
    assert result.returncode == 2 and "not available in this release" in result.stderr
