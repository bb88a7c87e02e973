"""Faults from outside, end to end: the MAVLink link freezing mid-flight, and groundctl
killed with SIGKILL while it owns a simulated vehicle. Each ends with the vehicle on the
ground, a readable log and no process left behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from groundctl.logs.writer import read_ticks
from tests.e2e.conftest import free_udp_port, recv
from tests.e2e.proxy import FreezableLink
from tests.e2e.test_fly import HOVER_MISSION, finish, flight_folders

pytestmark = pytest.mark.timeout(600)


def test_a_three_second_link_freeze_ends_landed_with_the_table_and_no_traceback(
    start_bridge: Any, tmp_path: Path
) -> None:
    """The MAVLink link (not mocap) carries nothing for 3 s while the vehicle hovers
    offboard: the vehicle's own offboard-loss failsafe acts, groundctl's guard calls the
    link lost within its window, the vision forwarder keeps trying and resumes when the
    link returns, and groundctl lands, prints its table and exits with a message."""
    api, ground, command = free_udp_port(), free_udp_port(), free_udp_port()
    link = FreezableLink(api, ground)
    bridge = start_bridge(
        "--quiet", "--mocap", f"natnet://127.0.0.1:{command}",
        "--mocap-data-port", str(free_udp_port()), "--param", "EKF2_EV_CTRL=3",
        api_port=api,
    )  # fmt: skip
    gcs = bridge.gcs()
    mission = tmp_path / "hover.toml"
    mission.write_text(HOVER_MISSION.format(name="freeze", land_after_hold=1.0))
    logs = tmp_path / "logs"
    flight = subprocess.Popen(
        [sys.executable, "-m", "groundctl.cli", "fly", str(mission), "--connect",
         f"udpin://127.0.0.1:{ground}", "--mocap", f"natnet://127.0.0.1:{command}",
         "--log-dir", str(logs)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert recv(gcs, "STATUSTEXT", 120.0, lambda m: "Mode: OFFBOARD" in m.text), finish(flight)
        recv(gcs, "HEARTBEAT", 3.0, lambda m: False)  # hover a while
        link.freeze(3.0)
        code, out, err = finish(flight)
    finally:
        link.close()
    assert "Traceback" not in err, err[-4000:]
    assert code != 0  # the flight did not complete: the guard stopped it
    (folder,) = flight_folders(logs)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["reason"].startswith("link lost"), metrics["reason"]
    assert "link lost" in out + err  # the operator is told, in words
    assert "RMSE" in out or "rmse" in out.lower()  # the table was printed
    events = (folder / "events.log").read_text()
    assert "vision forwarding resumed" in events, events
    # the vehicle is on the ground and disarmed
    landed = recv(gcs, "HEARTBEAT", 30.0, lambda m: not m.base_mode & 128)
    assert landed is not None
    assert len(read_ticks(folder)["t"]) > 300


def _sim_bridges_of(pid: int) -> list[int]:
    """sim-bridge processes started with ``--parent-pid pid`` (ours, not another test's)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"sim_bridge.cli" in argv and str(pid).encode() in argv:
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not stat.exists() or stat.read_text().rpartition(")")[2].split()[0] != "Z"


@pytest.mark.parametrize("front_end", ["fly", "console"])
def test_sigkill_of_groundctl_with_sim_leaves_no_sim_bridge(front_end: str, tmp_path: Path) -> None:
    if front_end == "fly":
        mission = tmp_path / "hover.toml"
        mission.write_text(HOVER_MISSION.format(name="kill", land_after_hold=1.0))
        args = ["fly", str(mission), "--sim", "--log-dir", str(tmp_path / "logs")]
        env = dict(os.environ)
    else:
        args = ["console", "--sim", "--log-dir", str(tmp_path / "logs")]
        env = dict(os.environ, TERM="xterm-256color", COLUMNS="120", LINES="40")
    if front_end == "console":  # a screen needs a terminal: give it a pseudo-terminal
        import pty

        leader, follower = pty.openpty()
        process = subprocess.Popen(
            [sys.executable, "-m", "groundctl.cli", *args], cwd=tmp_path, env=env,
            stdin=follower, stdout=follower, stderr=follower,
        )  # fmt: skip
        os.close(follower)
    else:
        leader = None
        process = subprocess.Popen(
            [sys.executable, "-m", "groundctl.cli", *args], cwd=tmp_path, env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        owners = [process.pid]
        bridges: list[int] = []
        while not bridges and time.monotonic() < deadline:
            if leader is not None:  # keep the screen's output drained
                import select

                while select.select([leader], [], [], 0)[0]:
                    try:
                        os.read(leader, 65536)
                    except OSError:
                        break
            bridges = [b for owner in owners for b in _sim_bridges_of(owner)]
            time.sleep(0.2)
        assert bridges, f"{front_end} --sim started no sim-bridge within 120 s"
        if front_end == "fly":  # flying: the vehicle's loop is running
            while not list((tmp_path / "logs").glob("*/ticks.csv")):
                assert time.monotonic() < deadline, "the flight did not start"
                time.sleep(0.2)
        time.sleep(2.0)
        process.send_signal(signal.SIGKILL)
        process.wait(5)
        killed = time.monotonic()
        while any(_alive(b) for b in bridges) and time.monotonic() - killed < 2.0:
            time.sleep(0.05)
        left = [b for b in bridges if _alive(b)]
        assert not left, f"sim-bridge {left} still running 2 s after SIGKILL of groundctl"
    finally:
        if process.poll() is None:
            process.kill()
        for pid in _sim_bridges_of(process.pid):
            os.kill(pid, signal.SIGKILL)
        if leader is not None:
            os.close(leader)
