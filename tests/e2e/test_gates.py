"""The gates before arming, on sim-bridge over MAVLink and NatNet: a lab's set-up gone
wrong — the mocap's up axis, its yaw, the vehicle's estimate off the mocap, PX4's own
pre-arm failure, a pose outside the geofence — is refused before arming, one line per
gate with the values and the fix, and the vehicle is never armed (its heartbeats on the
ground station's link, the commands it received); a set-up that matches passes every
gate and flies."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.conftest import free_udp_port
from tests.e2e.test_fly import finish, flight_folders

pytestmark = pytest.mark.timeout(240)

SHORT_HOVER = """
[mission]
name = "gates"
[controller]
name = "cfo-mcpcc"
[[segment]]
type = "takeoff"
altitude = 1.0
[[segment]]
type = "hover"
duration = 2.0
[[segment]]
type = "land"
"""
MAV_MODE_FLAG_SAFETY_ARMED = 128
EXIT_REFUSED = 2


class Watch:
    """The ground station's link: every heartbeat's armed flag and every STATUSTEXT."""

    def __init__(self, bridge: Any) -> None:
        self.conn = bridge.gcs()
        self.armed = False
        self.texts: list[str] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            m = self.conn.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.2)
            if m is None:
                continue
            if m.get_type() == "HEARTBEAT" and m.autopilot != 8:
                self.armed |= bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            elif m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)


def fly_against(
    start_bridge: Any, tmp_path: Path, bridge_args: tuple[str, ...], fly_args: tuple[str, ...]
) -> tuple[int, str, str, Watch]:
    """sim-bridge with mocap and ``bridge_args``; ``groundctl fly`` of a short hover with
    ``fly_args``; returns its exit code, output and what the ground station saw."""
    api, command = free_udp_port(), free_udp_port()
    bridge = start_bridge(
        "--quiet", "--mocap", f"natnet://127.0.0.1:{command}", "--mocap-data-port",
        str(free_udp_port()), *bridge_args, api_port=api,
    )  # fmt: skip
    watch = Watch(bridge)
    mission = tmp_path / "gates.toml"
    mission.write_text(SHORT_HOVER)
    flight = subprocess.Popen(
        [sys.executable, "-m", "groundctl.cli", "fly", str(mission), "--connect",
         f"udpin://127.0.0.1:{api}", "--mocap", f"natnet://127.0.0.1:{command}",
         "--log-dir", str(tmp_path / "logs"), "--gate-wait", "3", *fly_args],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        code, out, err = finish(flight, timeout=180.0)
    finally:
        watch.close()
    return code, out, err, watch


GONE_WRONG = {
    "up-axis": (
        ("--mocap-up", "z", "--start", "1.5,1,0"),
        "frame",
        r"streams z-up-flu axes.*fix: --mocap-frame z-up-flu",
    ),
    "yaw-90": (
        ("--mocap-yaw", "90"),
        "frame",
        r"heading is -90° off.*fix: --mocap-frame motive-y-up --mocap-yaw 90",
    ),
    "estimate-3m": (
        ("--estimate-offset", "3,0,0"),
        "estimate",
        # 3 m off, to 3 cm: the estimate and the pose it is held against are a few ms
        # apart (it printed 2.999 m idle, 3.011 m with the cores loaded)
        r"N, E, D = \+(2\.9\d|3\.0\d), [+-]0\.0\d, [+-]0\.0\d m "
        r"\((2\.9[7-9]\d|3\.0[0-2]\d) m, limit 0\.05\)",
    ),
    "preflight-fail": (
        ("--preflight-fail", "horizontal position unstable"),
        "px4",
        r"PX4 says 'Preflight Fail: horizontal position unstable'",
    ),
    "outside-geofence": (("--start", "6,0,0"), "geofence", r"pose N, E, D = \+6\.00, .* outside"),
}
"""sim-bridge's options that make the mistake, the gate that must catch it, what it says."""


@pytest.mark.parametrize(("bridge_args", "gate", "said"), GONE_WRONG.values(), ids=GONE_WRONG)
def test_a_set_up_gone_wrong_is_refused_before_arming_with_its_fix(
    start_bridge: Any, tmp_path: Path, bridge_args: tuple[str, ...], gate: str, said: str
) -> None:
    code, out, err, watch = fly_against(start_bridge, tmp_path, bridge_args, ())
    assert code == EXIT_REFUSED, f"{out}\n{err[-3000:]}"
    refusal = [line for line in err.splitlines() if line.strip().startswith(f"gate {gate}: FAIL")]
    assert refusal, err[-3000:]
    assert re.search(said, refusal[-1]), refusal[-1]
    assert "refused before arming, nothing armed" in err
    assert not watch.armed and not any(t.startswith("Armed") for t in watch.texts)
    (folder,) = flight_folders(tmp_path / "logs")
    events = (folder / "events.log").read_text()
    assert f"gate {gate}: FAIL" in events and "preflight → refused" in events
    assert "arm: " not in events  # no arming asked for at all


def test_a_matching_set_up_passes_every_gate_and_flies(start_bridge: Any, tmp_path: Path) -> None:
    """Motive streaming Z up and turned 90°, groundctl told so: every gate passes."""
    code, out, err, watch = fly_against(
        start_bridge, tmp_path, ("--mocap-up", "z", "--mocap-yaw", "90"),
        ("--mocap-frame", "z-up-flu", "--mocap-yaw", "90"),
    )  # fmt: skip
    assert code == 0, f"{out}\n{err[-3000:]}"
    assert watch.armed and "completed" in out
    (folder,) = flight_folders(tmp_path / "logs")
    events = (folder / "events.log").read_text()
    passed = re.search(r"preflight → arming: gates passed: (.*?), reference", events)
    assert passed is not None, events
    assert passed.group(1).split(", ") == [
        "pose", "link", "geofence", "mocap-rate", "frame", "estimate", "vision", "px4", "battery",
    ]  # fmt: skip
    assert "FAIL" not in events


def test_a_skipped_gate_is_said_and_the_flight_arms(start_bridge: Any, tmp_path: Path) -> None:
    code, out, err, watch = fly_against(
        start_bridge, tmp_path, ("--estimate-offset", "0.2,0,0"), ("--skip-gate", "estimate")
    )
    assert code == 0, f"{out}\n{err[-3000:]}"
    assert watch.armed
    (folder,) = flight_folders(tmp_path / "logs")
    events = (folder / "events.log").read_text()
    found = re.search(
        r"gate estimate: skipped — FAIL: vehicle − mocap N, E, D = \+([\d.]+),", events
    )
    assert found is not None and abs(float(found.group(1)) - 0.2) < 0.03, events
