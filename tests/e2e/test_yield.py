"""groundctl is never the only authority over the vehicle: another ground station's Hold,
Land or Position, an operator's disarm on another link, and PX4's own offboard-loss
failsafe each end groundctl's authority mid-mission. From the moment groundctl sees the
change, the vehicle receives no setpoint and no command from it (sim-bridge's receipts:
every setpoint and command, its sender and the time it came off the socket), groundctl
says so (``YIELDED: … by another source at t = …``) and exits with its own code once the
vehicle has disarmed, whoever landed it."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from labspec import receipts
from tests.e2e.conftest import free_udp_port, recv
from tests.e2e.proxy import FreezableLink
from tests.e2e.test_fly import HOVER_MISSION, finish, flight_folders

MAV_CMD_DO_SET_MODE, MAV_CMD_ARM = 176, 400
MODES = {"HOLD": (4, 3), "LAND": (4, 6), "POSCTL": (3, 0)}
"""PX4's (main, sub) modes, as DO_SET_MODE carries them."""
GROUNDCTL_SYSTEM = 245
"""MAVSDK's system id as a ground station."""
FLIGHT_COMMANDS = {176, 400, 21, 22, 20}
"""DO_SET_MODE, COMPONENT_ARM_DISARM, NAV_LAND, NAV_TAKEOFF, NAV_RETURN_TO_LAUNCH: what
groundctl commands (MAVSDK's own message requests are not groundctl's doing)."""
IN_FLIGHT = 0.02
"""s a datagram sent just before groundctl saw the change may still be on its way."""
EXIT_YIELDED = 3

pytestmark = pytest.mark.timeout(300)


class Receipts:
    """Every receipt sim-bridge sends, collected on a loopback port."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.setpoints: list[float] = []
        self.commands: list[receipts.CommandReceipt] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.sock.recv(256)
            except OSError:
                continue
            setpoint = receipts.decode(data)
            if setpoint is not None:
                self.setpoints.append(setpoint.received)
            command = receipts.decode_command(data)
            if command is not None:
                self.commands.append(command)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.sock.close()


class Lab:
    """sim-bridge with mocap, a second ground station on its GCS link, and ``groundctl
    fly`` of a hover mission against its API link (through a relay whose uplink the test
    can mute), flown until it is OFFBOARD and a few seconds on."""

    def __init__(self, start_bridge: Any, tmp_path: Path, *extra: str, mocap: bool = True) -> None:
        self.receipts = Receipts()
        api, ground, command = free_udp_port(), free_udp_port(), free_udp_port()
        self.relay = FreezableLink(api, ground)
        args = ["--quiet", "--setpoint-receipts", f"127.0.0.1:{self.receipts.port}", *extra]
        if mocap:
            args += ["--mocap", f"natnet://127.0.0.1:{command}", "--mocap-data-port",
                     str(free_udp_port()), "--param", "EKF2_EV_CTRL=3"]  # fmt: skip
        self.bridge = start_bridge(*args, api_port=api)
        self.gcs = self.bridge.gcs()
        mission = tmp_path / "hover.toml"
        mission.write_text(HOVER_MISSION.format(name="hover", land_after_hold=1.0))
        self.logs = tmp_path / "logs"
        pose = (["--mocap", f"natnet://127.0.0.1:{command}"] if mocap
                else ["--position-source", "telemetry"])  # fmt: skip
        self.flight = subprocess.Popen(
            [sys.executable, "-m", "groundctl.cli", "fly", str(mission), "--connect",
             f"udpin://127.0.0.1:{ground}", *pose, "--log-dir", str(self.logs)],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        offboard = recv(self.gcs, "STATUSTEXT", 120.0, lambda m: "Mode: OFFBOARD" in m.text)
        assert offboard is not None, finish(self.flight)
        recv(self.gcs, "HEARTBEAT", 4.0, lambda m: False)  # hover a while, the link drained

    def command(self, cmd: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.gcs.mav.command_long_send(1, 1, cmd, 0, *p)

    def set_mode(self, mode: str) -> None:
        main, sub = MODES[mode]
        self.command(MAV_CMD_DO_SET_MODE, 1, main, sub)

    def folder(self) -> Path:
        (folder,) = flight_folders(self.logs)
        return folder

    def yielded_at(self, timeout: float = 20.0) -> float:
        """The CLOCK_MONOTONIC time groundctl saw the change (its events.log)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for folder in flight_folders(self.logs):
                origin = json.loads((folder / "config.json").read_text())["clock_origin"]
                for line in (folder / "events.log").read_text().splitlines():
                    stamp, _, text = line.strip().partition(" ")
                    if "→ yielded: YIELDED" in text:
                        return origin + float(stamp)
            recv(self.gcs, "HEARTBEAT", 0.2, lambda m: False)
        raise AssertionError(f"groundctl never yielded: {finish(self.flight)}")

    def finish(self) -> tuple[int, str, str]:
        try:
            return finish(self.flight)
        finally:
            self.receipts.close()
            self.relay.close()


def assert_nothing_sent_after(lab: Lab, seen: float) -> None:
    """Setpoints reached the vehicle until groundctl saw the change, none after; no
    command of groundctl's after it either (the other station's came)."""
    setpoints = lab.receipts.setpoints
    assert any(t < seen for t in setpoints), "no setpoint receipts at all: is the test blind?"
    late = [round(t - seen, 4) for t in setpoints if t > seen + IN_FLIGHT]
    assert late == [], f"setpoints reached the vehicle after groundctl yielded: {late}"
    ours = [c for c in lab.receipts.commands
            if c.source_system == GROUNDCTL_SYSTEM and c.command in FLIGHT_COMMANDS]  # fmt: skip
    assert any(c.received < seen for c in ours)  # the arm and OFFBOARD, at least
    after = [
        (c.command, round(c.received - seen, 3)) for c in ours if c.received > seen + IN_FLIGHT
    ]
    assert after == [], f"groundctl sent commands after it yielded: {after}"


def assert_yielded(lab: Lab, code: int, out: str, err: str, cause: str) -> None:
    assert code == EXIT_YIELDED, f"{out}\n{err[-3000:]}"
    assert f"YIELDED: {cause} by another source at t = " in out
    assert "Traceback" not in err
    folder = lab.folder()
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["yielded"] and metrics["outcome"] == "yielded"
    assert not metrics["completed"] and not metrics["lost_control"]
    events = (folder / "events.log").read_text()
    assert f"mission → yielded: YIELDED: {cause} by another source" in events
    assert "trajectory complete" not in events and "GUARD" not in events


@pytest.mark.parametrize("mode", ["HOLD", "LAND", "POSCTL"])
def test_another_stations_mode_mid_mission_hands_the_vehicle_over(
    start_bridge: Any, tmp_path: Path, mode: str
) -> None:
    """The other station switches the vehicle to ``mode`` (Position with its joystick
    streaming, as PX4 needs); then, but for Land, lands it itself."""
    extra = ("--param", "COM_RC_IN_MODE=1") if mode == "POSCTL" else ()
    lab = Lab(start_bridge, tmp_path, *extra)
    stop_sticks = threading.Event()

    def sticks() -> None:  # MANUAL_CONTROL, centred, at 20 Hz
        while not stop_sticks.wait(0.05):
            lab.gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)

    if mode == "POSCTL":
        threading.Thread(target=sticks, daemon=True).start()
        time.sleep(0.3)
    try:
        lab.set_mode(mode)
        seen = lab.yielded_at()
        assert lab.flight.poll() is None  # armed in the other's hands: groundctl waits
        recv(lab.gcs, "HEARTBEAT", 2.0, lambda m: False)  # it sends nothing meanwhile
        if mode != "LAND":
            lab.set_mode("LAND")
        stop_sticks.set()
        code, out, err = lab.finish()
    finally:
        stop_sticks.set()
    assert_nothing_sent_after(lab, seen)
    assert_yielded(lab, code, out, err, mode)


def test_an_operators_disarm_on_another_link_hands_the_vehicle_over(
    start_bridge: Any, tmp_path: Path
) -> None:
    lab = Lab(start_bridge, tmp_path)
    lab.command(MAV_CMD_ARM, 0, 21196)  # force: in the air, as an RC kill switch does
    seen = lab.yielded_at()
    code, out, err = lab.finish()
    assert_nothing_sent_after(lab, seen)
    assert_yielded(lab, code, out, err, "disarmed")


def test_px4s_offboard_loss_failsafe_hands_the_vehicle_over(
    start_bridge: Any, tmp_path: Path
) -> None:
    """The test stops groundctl's stream on its way (the relay drops the uplink, the
    vehicle still talks): after COM_OF_LOSS_T PX4's failsafe holds, groundctl sees Hold
    and yields; the uplink back, nothing of groundctl's reaches the vehicle again."""
    lab = Lab(start_bridge, tmp_path, mocap=False)
    lab.relay.uplink_muted.set()
    seen = lab.yielded_at()
    lab.relay.uplink_muted.clear()
    recv(lab.gcs, "HEARTBEAT", 2.0, lambda m: False)
    lab.set_mode("LAND")
    code, out, err = lab.finish()
    assert_nothing_sent_after(lab, seen)
    assert_yielded(lab, code, out, err, "HOLD")
    events = (lab.folder() / "events.log").read_text()
    assert "Failsafe: offboard signal lost" in events
