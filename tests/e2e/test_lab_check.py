"""``groundctl lab-check`` against sim-bridge over MAVLink and NatNet, as a lab runs it:
the vehicle on the ground, then turned by hand (sim-bridge's ``--hand``: an operator's
roll, pitch and yaw), a mocap set up wrong on purpose. It finds the mocap world's turn
from the magnetometer, the rigid body's turn on the vehicle from the motion, the up axis
from the floor, the mocap's delay from the motion against the vehicle's own attitude, and
EKF2's settings that are not the lab's; it never arms."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.conftest import free_udp_port
from tests.e2e.test_gates import Watch

pytestmark = pytest.mark.timeout(240)
TRANSPORT = 0.002
"""s of NatNet over loopback and decoding, beside sim-bridge's stated latency."""


def lab_check(
    start_bridge: Any, tmp_path: Path, bridge: tuple[str, ...], *check: str
) -> tuple[int, str, Watch]:
    api, command = free_udp_port(), free_udp_port()
    vehicle = start_bridge(
        "--quiet", "--mocap", f"natnet://127.0.0.1:{command}", "--mocap-data-port",
        str(free_udp_port()), *bridge, api_port=api,
    )  # fmt: skip
    watch = Watch(vehicle)
    try:
        result = subprocess.run(
            [sys.executable, "-m", "groundctl.cli", "lab-check", "--connect",
             f"udpin://127.0.0.1:{api}", "--mocap", f"natnet://127.0.0.1:{command}", *check],
            cwd=tmp_path, capture_output=True, text=True, timeout=200, check=False,
        )  # fmt: skip
    finally:
        watch.close()
    return result.returncode, result.stdout, watch


def test_lab_check_finds_the_turns_and_the_delay_with_the_vehicle_turned_by_hand(
    start_bridge: Any, tmp_path: Path
) -> None:
    """The mocap world turned 90° from north, the rigid body 30° on the vehicle, frames
    45 ms late: on the ground the magnetometer sees the two turns together (60°), the turn
    by hand tells them apart."""
    world, body, latency = 90, 30, 45
    code, out, watch = lab_check(
        start_bridge, tmp_path,
        ("--mocap-yaw", str(world), "--mocap-body-yaw", str(body), "--mocap-latency",
         str(latency), "--hand", "10"),
        "--still", "2", "--turn", "27",
    )  # fmt: skip
    assert code == 1, out  # something to fix: the frame, and EKF2 (sim-bridge's EV_CTRL 0)
    assert not watch.armed and not any(t.startswith("Armed") for t in watch.texts)
    assert re.search(r"heading: the mocap's north is \+60° from the magnetometer's", out), out
    found = re.search(r"the mocap shows a motion (\d+) ms after PX4's own attitude", out)
    assert found is not None, out
    assert abs(int(found.group(1)) - (latency + TRANSPORT * 1e3)) <= 10, out
    yaw = re.search(r"body alignment: .*yaw ([+-][\d.]+)° on the vehicle", out)
    assert yaw is not None and abs(float(yaw.group(1)) - body) < 3.0, out
    assert f"fly with: groundctl fly MISSION --mocap-yaw {world} --mocap-body-yaw {body} ..." in out
    assert "param set EKF2_EV_CTRL 15" in out
    delay = re.search(r"EKF2_EV_DELAY: (\d+) ms", out)
    assert delay is not None and int(delay.group(1)) >= int(found.group(1))


def test_lab_check_finds_the_up_axis_on_the_ground(start_bridge: Any, tmp_path: Path) -> None:
    code, out, watch = lab_check(
        start_bridge, tmp_path, ("--mocap-up", "z", "--start", "1.5,1,0"), "--turn", "0"
    )
    assert code == 1, out
    assert "up axis: the mocap streams z-up-flu axes" in out
    assert "fly with: groundctl fly MISSION --mocap-frame z-up-flu" in out
    assert "not judged: the vehicle was not turned" in out
    assert not watch.armed
