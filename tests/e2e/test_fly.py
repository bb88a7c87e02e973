"""``groundctl fly`` as a real process against sim-bridge over UDP MAVLink and NatNet:
the circle on both tick paths, the guard (mocap loss, geofence), Ctrl-C and SIGKILL.

Bounds come from measurements, not hopes. The circle's RMSE bound for CFO-MCPCC is
0.03 m: loopback runs over the CFO inner loop measure 3–4 mm with the circle's gains, also
with both cores kept busy by other programs (sim-bridge runs above them); the margin covers
this kind of VM, where every process stalls for up to ~220 ms now and then.

cfo-mcpcc also flies over sim-bridge's PX4 loop on PX4 SIH's airframe, the one that
reproduces PX4 SITL's attitude response (docs/px4-attitude-bode.png): a controller that
would oscillate on PX4 fails there. That flight names the identified vehicle file, so the
stability check runs before arming. Every controller flies that loop in lockstep, through
the same flight core (tests/flight/test_every_controller.py).
"""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundctl.logs.writer import read_ticks
from groundctl.mission.schema import load_mission
from tests.e2e.conftest import Bridge, free_udp_port, recv

CIRCLE = Path(__file__).parents[2] / "missions" / "circle.toml"
PX4_LOOP = ["--inner", "px4", "--vehicle", "px4-sih", "--model",
            str(CIRCLE.parent / "vehicles" / "sim-bridge-px4-sih.toml")]  # fmt: skip
"""sim-bridge's PX4 loop on the SIH airframe, with its identified vehicle file."""
CFO_RMSE_BOUND = 0.03
CFO_PX4_LOOP_RMSE_BOUND = 0.04
"""Over the PX4 loop cfo-mcpcc measured 24 mm in loopback (26 mm on PX4 SITL itself)."""
ARTEFACTS = [
    "ticks.csv", "telemetry.csv", "events.log", "mission.toml", "config.json",
    "metrics.json", "trajectory.png", "error.png", "f_hat.png",
]  # fmt: skip

HOVER_MISSION = """
[mission]
name = "{name}"
[controller]
name = "cfo-mcpcc"
[controller.gains]
k_v = [2.0, 2.0, 2.0]
observer_omega = [1.0, 1.0, 1.0]
[[segment]]
type = "takeoff"
altitude = 1.0
[[segment]]
type = "hover"
duration = 30.0
[[segment]]
type = "land"
[guard]
land_after_hold = {land_after_hold}
"""


def groundctl(*args: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "groundctl.cli", "fly", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish(process: subprocess.Popen[str], timeout: float = 240.0) -> tuple[int, str, str]:
    try:
        out, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        raise AssertionError(f"groundctl fly did not finish:\n{out}\n{err[-3000:]}") from None
    return process.returncode, out, err


def flight_folders(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir() if p.is_dir())


def recompute(folder: Path, window: list[float]) -> dict[str, Any]:
    """RMSE, MAE, max per axis straight from ticks.csv, independently of groundctl."""
    rows = np.genfromtxt(folder / "ticks.csv", delimiter=",", names=True)
    keep = (rows["t"] >= window[0]) & (rows["t"] <= window[1]) & (rows["guard_tripped"] < 0.5)
    error = np.column_stack([rows[a][keep] - rows[f"ref_{a}"][keep] for a in "xyz"])
    return {
        "rmse_m": float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
        "mae_m": np.mean(np.abs(error), axis=0),
        "max_err_m": np.max(np.abs(error), axis=0),
    }


def test_a_reference_outside_the_geofence_is_refused_before_arming(tmp_path: Path) -> None:
    mission = tmp_path / "out.toml"
    mission.write_text(
        HOVER_MISSION.format(name="out", land_after_hold=2.0).replace(
            'type = "hover"\nduration = 30.0', 'type = "goto"\nposition = [2.5, 0.0, -1.0]'
        )
        + "geofence_max = [1.0, 5.0, 0.5]\n"
    )
    code, out, err = finish(
        groundctl(str(mission), "--sim", "--log-dir", str(tmp_path), cwd=tmp_path)
    )
    assert code == 2, f"{out}\n{err[-3000:]}"
    assert "the reference leaves the guard's limits" in err
    (folder,) = flight_folders(tmp_path)
    assert "arm: accepted" not in (folder / "events.log").read_text()


def test_circle_with_cfo_mcpcc_on_natnet_mocap(tmp_path: Path) -> None:
    code, out, err = finish(
        groundctl(
            str(CIRCLE), "--sim", "--log-dir", str(tmp_path), "--json", "m.json", cwd=tmp_path
        )
    )
    assert code == 0, f"{out}\n{err[-3000:]}"
    assert "cfo-mcpcc" in out and "completed" in out  # the metrics table
    progress = re.findall(r"cfo-mcpcc +t +(\d+)\.\d/37\.6 s", err)  # a line a second
    assert len(progress) >= 30 and int(progress[-1]) >= 36
    (folder,) = flight_folders(tmp_path)
    for name in ARTEFACTS:
        assert (folder / name).stat().st_size > 0, name
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics == json.loads((tmp_path / "m.json").read_text())[0]
    assert metrics["completed"] and not metrics["lost_control"]
    assert metrics["rmse_m"] < CFO_RMSE_BOUND
    assert metrics["mocap_rate_hz"] == pytest.approx(120.0, abs=3.0)
    again = recompute(folder, metrics["window_s"])
    assert metrics["rmse_m"] == pytest.approx(again["rmse_m"], rel=1e-3, abs=1e-5)
    assert metrics["mae_m"] == pytest.approx(list(again["mae_m"]), rel=1e-3, abs=1e-5)
    assert metrics["max_err_m"] == pytest.approx(list(again["max_err_m"]), rel=1e-3, abs=1e-5)
    events = (folder / "events.log").read_text()
    expected = [
        "arm: accepted", "offboard start: accepted", "flight mode OFFBOARD",
        "trajectory complete: landing", "land: accepted", "landed and disarmed",
    ]  # fmt: skip
    for line in expected:
        assert line in events, line
    # its loop above the machine's other programs, or said why not (tests/runtime)
    assert re.search(r"priority: (niceness -5|runs at niceness -?\d+, not -5: raising)", events)
    # the vehicle's own telemetry: it flew OFFBOARD at about 1 m, and ended disarmed
    telemetry = np.genfromtxt(folder / "telemetry.csv", delimiter=",", names=True, dtype=None)
    modes = [m.decode() if isinstance(m, bytes) else m for m in telemetry["mode"]]
    offboard = np.array([m == "OFFBOARD" for m in modes])
    assert offboard.any() and np.median(-telemetry["down"][offboard]) > 0.8
    assert telemetry["armed"][-1] == 0
    config = json.loads((folder / "config.json").read_text())
    flown = load_mission(CIRCLE).config_for("cfo-mcpcc")
    assert config["gains"]["k_v"] == list(flown.k_v) and config["gains_from"] == "mission"
    assert metrics["observer_input"] == "realised"
    # one controller step per pose, as it arrived, each receipted by the vehicle
    assert config["tick"] == "mocap" and "loop: a tick per new pose" in events
    ticks = {k: np.asarray(v) for k, v in read_ticks(folder).items()}
    flown = ticks["guard_tripped"] < 0.5
    arrival, handoff = ticks["pose_arrival"][flown], ticks["setpoint_handoff"][flown]
    received = ticks["vehicle_received"][flown]
    assert np.all(np.diff(arrival) > 0)  # no pose stepped on twice
    assert np.all(handoff >= arrival)
    seen = np.isfinite(received)
    # a receipt that comes back after the next setpoint was handed off is not matched (one
    # setpoint awaited at a time): the share missing measures the machine's load, which
    # `groundctl bench --latency` reports; here the path must work and keep its order
    assert seen.mean() > 0.5 and np.all(received[seen] >= handoff[seen])
    period = 1.0 / config["rate_hz"]  # the nominal the flight was built at (its pose rate)
    steps = ticks["step_dt"][flown][1:]
    assert np.all((steps >= 0.25 * period * (1 - 1e-5)) & (steps <= 2.5 * period * (1 + 1e-5)))
    assert np.median(steps) == pytest.approx(period, rel=0.25)
    for key in ("mocap_to_setpoint_p50_ms", "setpoint_to_vehicle_p99_ms"):
        assert math.isfinite(metrics[key]) and metrics[key] > 0
    assert "mocap→sp p50/p99 ms" in out
    # the flight core's phases, each with its cause
    for phase in ("preflight → arming", "arming → offboard", "offboard → mission",
                  "mission → landing", "landing → landed"):  # fmt: skip
        assert phase in events, phase


def test_circle_with_cfo_mcpcc_over_the_px4_loop(tmp_path: Path) -> None:
    one_lap = tmp_path / "circle.toml"  # one lap of circle.toml: the same gains and guard
    one_lap.write_text(CIRCLE.read_text().replace("laps = 2", "laps = 1"))
    code, out, err = finish(
        groundctl(str(one_lap), "--sim", *PX4_LOOP, "--log-dir", str(tmp_path), cwd=tmp_path)
    )
    assert code == 0, f"{out}\n{err[-3000:]}"
    (folder,) = flight_folders(tmp_path)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["completed"] and metrics["rmse_m"] < CFO_PX4_LOOP_RMSE_BOUND
    events = (folder / "events.log").read_text()
    assert "stability check: cfo-mcpcc meets the margins" in events
    assert re.search(r"\(pose 1[12]\d\.\d\d Hz, \d+ ms late, velocity differentiated\)", events)


def test_the_paper_literal_observer_input_is_refused_on_the_px4_loop(tmp_path: Path) -> None:
    """Table 2's gains with the commanded observer input: unstable on a PX4-like attitude
    loop, refused before arming with the margins and a gain set that meets them."""
    literal = tmp_path / "literal.toml"
    text = re.sub(r"\[controller\.gains\]\n(?:[^\[\n].*\n|\n)*",
                  '[controller.gains]\nwhy = "Table 2"\nobserver_input = "commanded"\n\n',
                  CIRCLE.read_text(), count=1)  # fmt: skip
    literal.write_text(text)
    code, out, err = finish(
        groundctl(str(literal), "--sim", *PX4_LOOP, "--log-dir", str(tmp_path), cwd=tmp_path)
    )
    assert code == 2, f"{out}\n{err[-3000:]}"
    assert "Refused before arming" in err and "UNSTABLE" in err
    assert "--force" in err and f"groundctl tune {literal}" in err
    assert len([line for line in err.splitlines() if "margins" in line]) <= 3
    assert "arm:" not in err


def test_a_controller_faster_than_the_pose_stream_ticks_at_the_missions_fixed_rate(
    tmp_path: Path,
) -> None:
    """NLADRC (registered at 250 Hz) ticks on deadlines at the mission's 100 Hz, not on
    poses. Every controller flies the circle over the PX4 loop in lockstep through the
    same core (tests/flight/test_every_controller.py); over the wire the shell is the same
    for all, so one of them, on the fixed-rate path, flies here."""
    one_lap = tmp_path / "circle.toml"  # one lap of circle.toml: the same gains and guard
    one_lap.write_text(CIRCLE.read_text().replace("laps = 2", "laps = 1"))
    code, out, err = finish(
        groundctl(
            str(one_lap),
            "--sim",
            "--controller",
            "nladrc",
            "--log-dir",
            str(tmp_path),
            cwd=tmp_path,
        )
    )
    assert code == 0, f"{out}\n{err[-3000:]}"
    (folder,) = flight_folders(tmp_path)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["controller"] == "nladrc" and metrics["completed"]
    assert metrics["rmse_m"] < 0.5 and metrics["loop_rate_hz"] == 100.0
    events = (folder / "events.log").read_text()
    assert "fixed rate: the controller runs at 250 Hz, faster than the" in events
    assert "loop: 100 Hz deadlines" in events and "landed and disarmed" in events


def test_geofence_breach_holds(tmp_path: Path) -> None:
    # the reference stays inside the fence (a mission whose reference leaves it is refused
    # before arming); a 9 m/s gust from the south pushes the vehicle ~0.11 m, out of it
    mission = tmp_path / "fence.toml"
    mission.write_text(
        HOVER_MISSION.format(name="fence", land_after_hold=2.0)
        + "geofence_max = [0.08, 5.0, 0.5]\n"
        + "[[disturbance]]\nat = 6.0\nwind = [9.0, 0.0, 0.0]\n"
    )
    code, out, err = finish(
        groundctl(str(mission), "--sim", "--log-dir", str(tmp_path), cwd=tmp_path)
    )
    assert code == 1, f"{out}\n{err[-3000:]}"
    (folder,) = flight_folders(tmp_path)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["reason"].startswith("geofence") and metrics["lost_control"]
    events = (folder / "events.log").read_text()
    assert "GUARD: geofence" in events
    guard_at = _event_time(events, "GUARD: geofence")
    assert _event_time(events, "hold: accepted") - guard_at < 1.0
    assert _event_time(events, "flight mode HOLD", after=guard_at) - guard_at < 1.0
    assert _event_time(events, "land: accepted") - guard_at == pytest.approx(2.0, abs=0.6)
    assert "landed and disarmed" in events
    ticks = read_ticks(folder)
    assert 0.08 < max(ticks["x"]) < 0.3  # the tick that tripped it, just past the fence


def _event_time(events: str, text: str, after: float = -1.0) -> float:
    for line in events.splitlines():
        stamp, _, message = line.strip().partition(" ")
        if text in message and float(stamp) >= after:
            return float(stamp)
    raise AssertionError(f"no event {text!r} in:\n{events}")


def _mocap_bridge(start_bridge: Any) -> tuple[Bridge, str]:
    command = free_udp_port()
    bridge = start_bridge(
        "--quiet", "--mocap", f"natnet://127.0.0.1:{command}",
        "--mocap-data-port", str(free_udp_port()), "--param", "EKF2_EV_CTRL=3",
    )  # fmt: skip
    return bridge, f"natnet://127.0.0.1:{command}"


def _fly_against(bridge: Bridge, mocap: str, mission: Path, logs: Path) -> subprocess.Popen[str]:
    return groundctl(
        str(mission), "--connect", f"udpin://127.0.0.1:{bridge.api_port}", "--mocap", mocap,
        "--log-dir", str(logs), cwd=logs.parent,
    )  # fmt: skip


def _wait_for_mode_text(gcs: Any, text: str, timeout: float) -> Any:
    return recv(gcs, "STATUSTEXT", timeout, lambda m: text in m.text)


def _hovering(
    start_bridge: Any, tmp_path: Path, land_after_hold: float, seconds: float
) -> tuple[Any, subprocess.Popen[str], Path]:
    """sim-bridge with mocap, ``groundctl fly`` of a hover mission against it, flown
    ``seconds`` past OFFBOARD: (GCS link, the groundctl process, its log root)."""
    bridge, mocap = _mocap_bridge(start_bridge)
    gcs = bridge.gcs()
    mission = tmp_path / "hover.toml"
    mission.write_text(HOVER_MISSION.format(name="hover", land_after_hold=land_after_hold))
    logs = tmp_path / "logs"
    flight = _fly_against(bridge, mocap, mission, logs)
    assert _wait_for_mode_text(gcs, "Mode: OFFBOARD", 120.0) is not None, finish(flight)
    recv(gcs, "HEARTBEAT", seconds, lambda m: False)  # fly on, keeping the link drained
    return gcs, flight, logs


def test_mocap_loss_holds_then_lands(start_bridge: Any, tmp_path: Path) -> None:
    gcs, flight, logs = _hovering(start_bridge, tmp_path, 1.5, 5.0)
    gcs.mav.param_set_send(1, 1, b"SIM_MOCAP_ON", 0.0, 6)
    stopped = time.monotonic()
    hold = _wait_for_mode_text(gcs, "Mode: AUTO.LOITER", 5.0)
    land = _wait_for_mode_text(gcs, "Mode: AUTO.LAND", 10.0)
    code, out, err = finish(flight)
    assert hold is not None and land is not None, err[-3000:]
    assert time.monotonic() - stopped < 15.0
    assert code == 1
    (folder,) = flight_folders(logs)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["reason"].startswith("mocap stale")
    events = (folder / "events.log").read_text()
    # Judged on groundctl's own clock, not the test's (the test process, the vehicle and
    # groundctl share two cores): the guard tripped once the newest pose was older than
    # the mocap timeout (0.3 s), within the guard's look (3 pose intervals) of it ...
    ticks = read_ticks(folder)
    assert ticks["guard_tripped"][-1] == 1.0
    assert 0.3 < ticks["mocap_age"][-1] < 0.3 + 0.1
    # ... and the vehicle held, then landed: PX4's own failsafe may land it (it has no
    # position without mocap either) before the guard's land_after_hold (1.5 s)
    guard_at = _event_time(events, "GUARD: mocap stale")
    assert _event_time(events, "hold: accepted", guard_at) - guard_at < 1.0
    assert _event_time(events, "flight mode LAND", guard_at) - guard_at < 1.5 + 0.5


def test_sigkill_mid_offboard_the_vehicle_leaves_offboard(
    start_bridge: Any, tmp_path: Path
) -> None:
    gcs, flight, logs = _hovering(start_bridge, tmp_path, 2.0, 4.0)
    flight.send_signal(signal.SIGKILL)
    killed, killed_wall = time.monotonic(), time.time()
    flight.wait(10)
    lost = _wait_for_mode_text(gcs, "offboard signal lost", 5.0)
    left = time.monotonic()
    assert lost is not None
    # COM_OF_LOSS_T (PX4 default 1 s) after the last setpoint, seen from the test's own
    # process: not before it, and no more than half a second after it on a loaded machine
    assert 1.0 - 0.1 <= left - killed <= 1.0 + 0.5
    (folder,) = flight_folders(logs)
    ticks = read_ticks(folder)
    assert len(ticks["t"]) > 300  # 4 s of 100 Hz ticks, readable after the kill
    # written up to the kill: the last row landed within ~0.1 s of it
    assert (folder / "ticks.csv").stat().st_mtime >= killed_wall - 0.1
    assert "offboard start: accepted" in (folder / "events.log").read_text()


def test_the_disturbance_schedule_reaches_the_sim_and_the_observer_sees_it(tmp_path: Path) -> None:
    mission = CIRCLE.with_name("circle-wind.toml")  # wind at 8 s, 0.3 kg load at 18 s
    code, out, err = finish(
        groundctl(str(mission), "--sim", "--log-dir", str(tmp_path), cwd=tmp_path)
    )
    assert code == 0, f"{out}\n{err[-3000:]}"
    (folder,) = flight_folders(tmp_path)
    events = (folder / "events.log").read_text()
    for line in ("set SIM_WIND_N = -3: accepted", "set SIM_PLD_MASS = 0.3: accepted"):
        assert line in events
    ticks = {k: np.asarray(v) for k, v in read_ticks(folder).items()}
    t = ticks["t"]

    def mean(column: str, start: float, end: float) -> float:
        return float(ticks[column][(t > start) & (t < end)].mean())

    # the wind's drag pushes south (−x): f̂_x follows, from ~0 before it
    assert mean("fhat_x", 4, 8) - mean("fhat_x", 11, 18) > 0.25
    # the load's weight, 0.3 kg × g over ~2.4 kg, pulls down (+z in NED)
    assert mean("fhat_z", 21, 30) - mean("fhat_z", 11, 18) > 0.8
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["rmse_m"] < 0.05


def test_the_vehicles_own_position_as_the_pose_source(tmp_path: Path) -> None:
    mission = tmp_path / "hover.toml"
    mission.write_text(
        HOVER_MISSION.format(name="hover", land_after_hold=2.0).replace(
            "duration = 30.0", "duration = 6.0"
        )
    )
    code, out, err = finish(
        groundctl(
            str(mission),
            "--sim",
            "--position-source",
            "telemetry",
            "--log-dir",
            str(tmp_path),
            cwd=tmp_path,
        )
    )
    assert code == 0, f"{out}\n{err[-3000:]}"
    (folder,) = flight_folders(tmp_path)
    config = json.loads((folder / "config.json").read_text())
    assert config["position_source"] == "telemetry"
    metrics = json.loads((folder / "metrics.json").read_text())
    # LOCAL_POSITION_NED at the 100 Hz groundctl asks for (PX4's onboard default is 30)
    assert 90.0 < metrics["mocap_rate_hz"] < 105.0
    assert metrics["completed"] and metrics["rmse_m"] < 0.1
    assert not (folder / "witness.csv").exists() and "witness_rmse_m" not in metrics


def test_the_vehicles_own_position_in_a_mocap_lab_is_scored_against_mocap(
    start_bridge: Any, tmp_path: Path
) -> None:
    """--position-source telemetry with --mocap: the mocap is forwarded (the vehicle's
    EKF2 fuses it) and logged beside the pose flown, in witness.csv and metrics.json."""
    bridge, mocap = _mocap_bridge(start_bridge)
    mission = tmp_path / "hover.toml"
    mission.write_text(
        HOVER_MISSION.format(name="hover", land_after_hold=2.0).replace(
            "duration = 30.0", "duration = 6.0"
        )
    )
    logs = tmp_path / "logs"
    flight = groundctl(
        str(mission), "--connect", f"udpin://127.0.0.1:{bridge.api_port}", "--mocap", mocap,
        "--position-source", "telemetry", "--log-dir", str(logs), cwd=tmp_path,
    )  # fmt: skip
    code, out, err = finish(flight)
    assert code == 0, f"{out}\n{err[-3000:]}"
    assert "(mocap)" in out  # the table's row for the flight as mocap saw it
    (folder,) = flight_folders(logs)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["completed"] and 90.0 < metrics["mocap_rate_hz"] < 105.0
    witness = np.loadtxt(folder / "witness.csv", delimiter=",", skiprows=1)
    ticks = {k: np.asarray(v) for k, v in read_ticks(folder).items()}
    assert len(witness) > 0.9 * len(ticks["t"])
    assert 0.0 < metrics["witness_rmse_m"] < 0.1
    # the vehicle's estimate is of the pose mocap sees: within centimetres of it
    common = min(len(witness), len(ticks["t"]))
    np.testing.assert_allclose(witness[:common, 0], ticks["t"][:common])
    gap = witness[:common, 2:5] - np.column_stack([ticks[a][:common] for a in "xyz"])
    assert float(np.sqrt(np.mean(np.sum(gap**2, axis=1)))) < 0.03


def test_ctrl_c_aborts_hold_then_land(start_bridge: Any, tmp_path: Path) -> None:
    gcs, flight, logs = _hovering(start_bridge, tmp_path, 1.0, 3.0)
    flight.send_signal(signal.SIGINT)
    interrupted = time.monotonic()
    assert _wait_for_mode_text(gcs, "Mode: AUTO.LOITER", 3.0) is not None
    assert time.monotonic() - interrupted < 0.5
    assert _wait_for_mode_text(gcs, "Mode: AUTO.LAND", 3.0) is not None
    code, out, err = finish(flight)
    assert code == 1 and "Ctrl-C: abort" in err
    (folder,) = flight_folders(logs)
    events = (folder / "events.log").read_text()
    assert "operator abort: hold, then land in 1 s" in events and "landed and disarmed" in events
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["reason"] == "operator abort" and not metrics["lost_control"]
