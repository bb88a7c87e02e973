"""The console scripts as a user runs them."""

import json
import re
import subprocess
import sys
from pathlib import Path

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


def sim_bridge(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        timeout=timeout,
    )


def test_sim_bridge_help_explains_how_to_connect():
    result = sim_bridge("--help")
    assert result.returncode == 0
    for needle in ("udpin://0.0.0.0:14540", "mavproxy.py", "--scenario", "side-payload"):
        assert needle in result.stdout


def test_sim_bridge_runs_prints_status_and_stops_cleanly():
    from tests.e2e.conftest import free_udp_port

    port = free_udp_port()
    result = sim_bridge(
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--gcs",
        "none",
        "--mocap",
        "none",
        "--duration",
        "2.5",
    )
    assert result.returncode == 0, result.stderr
    status = [line for line in result.stderr.splitlines() if line.startswith("t ")]
    assert len(status) >= 1 and "AUTO.LOITER" in status[0] and "disarmed" in status[0]
    assert "stopped at t =" in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--mocap", "udp://127.0.0.1"], "use none or natnet://HOST"),
        (["--mocap-rate", "5000"], "argument --mocap-rate: 5000 is outside [1, 1000]"),
        (["--vehicle", "nowhere.toml"], "neither a preset"),
        (["--speed", "0"], "argument --speed: 0 is outside [0.05, 100]"),
        (["--param", "COM_OF_LOSS_T=99"], "outside"),
        (["--payload", "slung:-1:0.3"], "mass must be > 0"),
        (["--mavlink", "foo://"], "'foo://' is not a MAVLink endpoint: use udpout:HOST:PORT"),
    ],
)
def test_sim_bridge_bad_options_are_clear_errors(args, message):
    result = sim_bridge("--gcs", "none", "--duration", "0.1", *args)
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize(
    ("argv", "option", "says"),
    [
        (["bench", "--step-cost", "--steps", "0"], "--steps", "0 is outside [1, 1e+07]"),
        (["bench", "--realtime", "--repeats", "-2"], "--repeats", "outside [1, 1000]"),
        (["bench", "wind-path", "--seeds", "x"], "--seeds", "'x' is not a whole number"),
        (["bench", "--realtime", "--duration", "inf"], "--duration", "inf is outside (0, ∞)"),
        (["bench", "wind-path", "--truncate", "-1"], "--truncate", "outside (0, ∞)"),
        (["fly", "missions/circle.toml", "--tick", "often"], "--tick", "invalid choice"),
        (["demo", "--duration", "nan"], "--duration", "nan is outside"),
    ],
)
def test_a_bad_value_for_groundctl_is_a_usage_error(argv, option, says, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and f"argument {option}" in err and says in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "option", "says"),
    [
        (["--seed", "-1"], "--seed", "-1 is outside [0, 4.29497e+09]"),
        (["--mocap-data-port", "70000"], "--mocap-data-port", "outside [1, 65535]"),
        (["--mocap-drop", "1.5"], "--mocap-drop", "1.5 is outside [0, 1]"),
        (["--mocap-rate", "0"], "--mocap-rate", "outside [1, 1000]"),
        (["--inner-rate", "-500"], "--inner-rate", "outside (0, ∞)"),
        (["--turbulence", "nan"], "--turbulence", "nan is outside [0, ∞)"),
        (["--speed", "1e9"], "--speed", "outside [0.05, 100]"),
        (["--parent-pid", "0"], "--parent-pid", "0 is outside [1, ∞)"),
        (["--duration", "abc"], "--duration", "'abc' is not a number"),
    ],
)
def test_a_bad_value_for_sim_bridge_is_a_usage_error(argv, option, says, capsys):
    from sim_bridge.cli import build_parser

    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and f"argument {option}" in err and says in err


def test_tune_prints_its_table_and_writes_a_mission_ready_to_fly(tmp_path, capsys):
    from groundctl.mission.schema import load_mission

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "tuned.toml"
    short = tmp_path / "circle.toml"  # half a lap: the same search, a quarter of the flying
    short.write_text(
        (root / "missions" / "circle.toml").read_text().replace("laps = 2", "laps = 0.5")
    )
    code = main(["tune", str(short), "--model",
                 str(root / "missions" / "vehicles" / "px4-sih.toml"), "--controllers",
                 "px4-pid", "--write", str(out)])  # fmt: skip
    printed = capsys.readouterr().out
    assert code == 0, printed
    (row,) = [line for line in printed.splitlines() if line.strip().startswith("px4-pid")]
    before, after = row.split("→")
    assert float(after.split()[0]) <= float(before.split()[-1])
    assert f"wrote {out}: groundctl fly {out}" in printed
    tuned = load_mission(out)
    assert tuned.config_for("px4-pid") != load_mission(short).config_for("px4-pid")
    assert "groundctl tune" in out.read_text()


def test_check_prints_the_feasibility_beside_the_margins(capsys):
    root = Path(__file__).resolve().parents[1]
    code = main(["check", str(root / "missions" / "figure8.toml"), "--model",
                 str(root / "missions" / "vehicles" / "px4-sih.toml"),
                 "--controllers", "cfo-mcpcc"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0, out
    assert "cfo-mcpcc meets the margins" in out
    assert "feasibility (the reference from the origin against the vehicle's limits):" in out
    assert "  predicted cfo-mcpcc: RMSE 0.03" in out  # 0.0364 m; PX4 SITL flew 0.0353


def test_preflight_prints_the_loss_probability_and_the_rmse_tail(tmp_path, capsys):
    root = Path(__file__).resolve().parents[1]
    rows = tmp_path / "rows.json"
    code = main(["preflight", str(root / "missions" / "circle.toml"), "--model",
                 str(root / "missions" / "vehicles" / "px4-sih.toml"), "--flights", "2",
                 "--plain", "--json", str(rows)])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0, out
    assert "2 lockstep flights per controller, hover thrust ±10 %" in out
    assert re.search(r"cfo-mcpcc: P\(lost control\) 0\.000 \[0\.000, 0\.658\] \(0 of 2\); "
                     r"RMSE p50 0\.0\d+ m, p95 0\.0\d+ m", out), out  # fmt: skip
    assert len(json.loads(rows.read_text())) == 2
