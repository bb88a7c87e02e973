"""``sim-bridge px4-lab``: real PX4 firmware (SITL, SIH simulator) in a motion-capture lab.

It starts PX4 SITL instance N in a working folder of its own with EKF2 set up for
external vision alone (:data:`labspec.lab_params.VISION_LAB`), reads SIH's ground
truth (HIL_STATE_QUATERNION on PX4's SIH display link, UDP 19410 + N) and serves it as an
OptiTrack Motive look-alike does — NatNet 4.1 with sim-bridge's noise, latency, dropout
and occlusion options — so that ``groundctl fly … --connect udpin://127.0.0.1:14540+N
--mocap natnet://…`` flies the real autopilot exactly as in a lab: groundctl reads the
mocap, forwards it as vision, and PX4's EKF2 fuses it.

PX4 is never part of this project: build it with ``shared/px4-sitl/build.sh`` and point
``--rootfs`` (or ``PX4_SITL_ROOTFS``) at the build's rootfs folder.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from groundctl.control.types import ConfigError
from labspec.arguments import POSITIVE, SEED, whole
from labspec.lab_params import VISION_LAB
from labspec.priority import VEHICLE_NICENESS, set_niceness
from sim_bridge.mocap.server import MocapOptions, NatNetServer
from sim_bridge.px4_truth import GeodeticOrigin, QuantisedPositionFilter

API_PORT = 14540
"""PX4 SITL instance N sends its onboard/API link to UDP 14540 + N."""
TRUTH_PORT = 19410
"""…and its SIH display link (HIL_STATE_QUATERNION) to UDP 19410 + N."""
FLIGHT_LOG = {"SDLOG_MODE": 0, "SDLOG_PROFILE": 1}
"""PX4's own flight log (ULog) from arming to disarming, its default topics: groundctl
downloads it into the flight's folder after each flight, as from a vehicle."""
QUIET = {"SDLOG_MODE": -1}
"""…or off (``--no-log``): it costs CPU and disk on every run."""
SIH_IMU = {"EKF2_ACC_NOISE": 1.0, "EKF2_GYR_NOISE": 0.09}
"""EKF2 told the noise of SIH's simulated IMU, as a lab tunes EKF2 to its vehicle's.
Armed, SIH adds white noise of 0.5, 1.7, 1.4 m/s² and 0.14, 0.07, 0.03 rad/s (x, y, z)
to every 250 Hz sample (``Sih::reconstruct_sensors_signals``); over EKF2's 10 ms step
that is 1.07 m/s² and 0.089 rad/s on the worst axis, against PX4's defaults of 0.35 and
0.015 (a real IMU's). Left at the defaults, EKF2 trusts its roll gyro 6× too much: its
tilt wanders 1–2° from SIH's truth and its east velocity by 0.13 m/s rms, which a loop
flying on ``--position-source telemetry`` chases (0.13 m RMSE against mocap on the
circle; 0.10 m with these)."""


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux prctl)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


@dataclass
class Px4Sitl:
    """PX4 SITL instance ``instance`` as a child process, in a fresh working folder (no
    parameters saved by an earlier run), with ``params`` set before EKF2 starts."""

    rootfs: Path
    instance: int = 0
    params: Mapping[str, float] = field(default_factory=dict)
    model: str = "sihsim_quadx"
    log_path: Path | None = None
    process: subprocess.Popen[bytes] | None = None
    workdir: Path | None = None

    def __post_init__(self) -> None:
        self.rootfs = Path(self.rootfs)
        if not (self.rootfs.parent / "bin" / "px4").is_file():
            raise ConfigError(
                f"no PX4 SITL build at {self.rootfs} (expected ../bin/px4 beside it): build it "
                "with shared/px4-sitl/build.sh and set PX4_SITL_ROOTFS to its rootfs folder"
            )
        if not 0 <= self.instance <= 9:
            raise ConfigError(f"PX4 instance must be 0..9, got {self.instance!r}")

    @property
    def bin(self) -> Path:
        return self.rootfs.parent / "bin"

    @property
    def api_port(self) -> int:
        return API_PORT + self.instance

    @property
    def truth_port(self) -> int:
        return TRUTH_PORT + self.instance

    @property
    def system_id(self) -> int:
        return self.instance + 1

    def start(self) -> None:
        lock = Path(f"/tmp/px4_lock-{self.instance}")
        if lock.exists() and self._server_answers():
            raise ConfigError(f"PX4 instance {self.instance} is already running (stop it first)")
        self.workdir = Path(tempfile.mkdtemp(prefix=f"px4-sitl-{self.instance}-"))
        env = dict(os.environ, PX4_SIM_MODEL=self.model, PX4_SIMULATOR="sihsim")
        for name, value in self.params.items():
            env[f"PX4_PARAM_{name}"] = f"{value:g}"
        log = open(self.log_path or self.workdir / "px4.log", "wb")  # noqa: SIM115
        self.process = subprocess.Popen(
            [str(self.bin / "px4"), "-d", "-i", str(self.instance), "-w", str(self.workdir),
             str(self.rootfs.parent / "etc")],
            env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent,
        )  # fmt: skip
        log.close()

    def _server_answers(self) -> bool:
        result = subprocess.run(
            [str(self.bin / "px4-listener"), "--instance", str(self.instance), "vehicle_status"],
            capture_output=True, timeout=10, check=False,
        )  # fmt: skip
        return b"not running" not in result.stdout + result.stderr

    def command(self, *args: str) -> str:
        """Run a PX4 shell command on this instance (``param set NAME V``, ``listener T``)."""
        result = subprocess.run(
            [str(self.bin / f"px4-{args[0]}"), "--instance", str(self.instance), *args[1:]],
            capture_output=True, timeout=10, check=False,
        )  # fmt: skip
        return (result.stdout + result.stderr).decode(errors="replace")

    def stop(self, timeout: float = 10.0) -> None:
        if self.process is not None and self.process.poll() is None:
            with contextlib.suppress(subprocess.TimeoutExpired, OSError):
                subprocess.run(
                    [str(self.bin / "px4-shutdown"), "--instance", str(self.instance)],
                    capture_output=True, timeout=timeout, check=False,
                )  # fmt: skip
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout)
        if self.workdir is not None and self.log_path is None:
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None


@dataclass
class TruthStats:
    samples: int = 0
    malformed: int = 0
    rate_hz: float = 0.0
    origin: GeodeticOrigin | None = None


class GroundTruthMocap:
    """HIL_STATE_QUATERNION from PX4 → smoothed NED pose → the NatNet server."""

    def __init__(
        self,
        truth_port: int,
        system_id: int,
        server: NatNetServer,
        stand: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        """``stand``: where (N, E m) in the mocap's world the vehicle stands at start."""
        from pymavlink import mavutil

        self.connection = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{truth_port}", source_system=250, source_component=197
        )
        self.truth_port = truth_port
        self.system_id = system_id
        self.server = server
        self.stand = np.array([stand[0], stand[1], 0.0])
        self.filter = QuantisedPositionFilter()
        self.stats = TruthStats()
        self.running = False
        self.thread: threading.Thread | None = None
        self._arrivals: list[float] = []

    def start(self, timeout: float = 30.0) -> None:
        """Wait for PX4 on the link, read SIH's origin, ask for ground truth at 250 Hz
        (PX4 delivers about 125), then stream in a thread."""
        deadline = time.monotonic() + timeout
        while self.connection.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is None:
            if time.monotonic() > deadline:
                raise ConnectionError(
                    f"no HEARTBEAT from PX4 on its SIH link (UDP {self.truth_port})"
                    f" within {timeout:g} s: is PX4 SITL instance {self.system_id - 1} running?"
                )
        self.stats.origin = GeodeticOrigin(
            self._param("SIH_LOC_LAT0", 47.397742),
            self._param("SIH_LOC_LON0", 8.545594),
            self._param("SIH_LOC_H0", 489.4),
        )
        from pymavlink.dialects.v20 import common

        for _ in range(3):  # over UDP, once more if the ACK is lost
            self.connection.mav.command_long_send(
                self.system_id, 1, common.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                common.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 4000, 0, 0, 0, 0, 0,
            )  # fmt: skip
            ack = self.connection.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
            if ack is not None and ack.command == common.MAV_CMD_SET_MESSAGE_INTERVAL:
                break
        self.running = True
        self.thread = threading.Thread(target=self._run, name="px4-truth", daemon=True)
        self.thread.start()

    def _param(self, name: str, default: float) -> float:
        for _ in range(3):
            self.connection.mav.param_request_read_send(self.system_id, 1, name.encode(), -1)
            reply = self.connection.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if reply is not None and reply.param_id == name:
                return float(reply.param_value)
        return default

    def _run(self) -> None:
        origin = self.stats.origin or GeodeticOrigin()
        while self.running:
            message = self.connection.recv_match(type="HIL_STATE_QUATERNION", blocking=True,
                                                 timeout=0.2)  # fmt: skip
            if message is None:
                continue
            now = time.monotonic()  # PX4 leaves time_usec at 0: stamp on arrival
            q = np.array(message.attitude_quaternion, dtype=np.float64)
            norm = float(np.linalg.norm(q))
            position = origin.to_ned(message.lat * 1e-7, message.lon * 1e-7, message.alt * 1e-3)
            velocity = np.array([message.vx, message.vy, message.vz], dtype=np.float64) * 0.01
            if not (math.isfinite(norm) and abs(norm - 1.0) < 0.01) or not np.all(
                np.isfinite(position)
            ):
                self.stats.malformed += 1
                continue
            smooth = self.filter.update(now, position, velocity)
            self.server.publish(smooth + self.stand, q / norm, now)
            self.stats.samples += 1
            self._arrivals = [t for t in self._arrivals if now - t <= 1.0] + [now]
            if len(self._arrivals) > 2:
                span = self._arrivals[-1] - self._arrivals[0]
                self.stats.rate_hz = (len(self._arrivals) - 1) / span if span > 0 else 0.0

    def stop(self) -> None:
        self.running = False
        if self.thread is not None:
            self.thread.join(timeout=2.0)
        self.connection.close()


def lab_parameters(
    extra: Mapping[str, float] | None = None, vision: bool = True, log: bool = True
) -> dict[str, float]:
    """The vision-only EKF2 setup (or, ``vision=False``, PX4's defaults: EKF2 on SIH's
    simulated GPS, barometer and magnetometer), PX4's log on from arming to disarming
    (or off), EKF2's IMU noise that of SIH (:data:`SIH_IMU`), then ``extra`` on top."""
    params: dict[str, float] = {p.name: p.value for p in VISION_LAB} if vision else {}
    params.update(FLIGHT_LOG if log else QUIET)
    params.update(SIH_IMU)
    params.update(extra or {})
    return params


def _pair(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        north, east = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,E in metres, got {text!r}") from None
    if not (math.isfinite(north) and math.isfinite(east) and abs(north) < 100 and abs(east) < 100):
        raise argparse.ArgumentTypeError(f"{text!r}: a lab is not that big (|N|, |E| < 100 m)")
    return north, east


def build_parser() -> argparse.ArgumentParser:
    from sim_bridge.cli import _param, add_mocap_arguments

    parser = argparse.ArgumentParser(
        prog="sim-bridge px4-lab",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Real PX4 firmware (SITL with its SIH simulator) in a motion-capture lab: starts\n"
            "PX4 instance N with EKF2 on external vision alone and serves SIH's ground truth as\n"
            "NatNet mocap. Then, as in a lab:\n"
            "  groundctl fly MISSION --connect udpin://127.0.0.1:1454N --mocap natnet://HOST:PORT"
        ),
    )
    px4 = parser.add_argument_group("PX4 SITL")
    px4.add_argument(
        "--rootfs", default=os.environ.get("PX4_SITL_ROOTFS"), metavar="DIR",
        help="the build's rootfs folder (default: $PX4_SITL_ROOTFS)",
    )  # fmt: skip
    px4.add_argument(
        "--instance", type=whole(0, 99), default=0, metavar="N", help="PX4 -i N (default 0)"
    )
    px4.add_argument(
        "--attach", action="store_true",
        help="bridge an instance that is already running instead of starting one",
    )  # fmt: skip
    px4.add_argument(
        "--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
        help="a PX4 parameter at start, on top of the lab's (repeatable)",
    )  # fmt: skip
    px4.add_argument("--px4-log", metavar="FILE", help="keep PX4's console output here")
    px4.add_argument(
        "--no-log", action="store_true",
        help="PX4's own flight log (ULog) off (default: on from arming to disarming)",
    )  # fmt: skip
    px4.add_argument(
        "--ekf", choices=("vision", "gps"), default="vision",
        help="EKF2 on the vision groundctl forwards (a mocap lab, default) or on SIH's GPS, "
        "baro and magnetometer (PX4's defaults: for --position-source telemetry)",
    )  # fmt: skip
    links = parser.add_argument_group("mocap link")
    add_mocap_arguments(parser, links)
    links.add_argument(
        "--stand-at", type=_pair, default=(0.0, 0.0), metavar="N,E",
        help="where the vehicle stands in the mocap's world, m (default: its origin)",
    )  # fmt: skip
    parser.add_argument("--seed", type=SEED, default=0, help="mocap noise seed")
    parser.add_argument("--duration", type=POSITIVE, metavar="S", help="stop after S seconds")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from sim_bridge.cli import mocap_options

    args = build_parser().parse_args(argv)
    # the lab's mocap and its vehicle have processors of their own: above the flight's
    # programs, as sim-bridge runs (PX4 SITL, started from here, inherits it)
    refused = set_niceness(VEHICLE_NICENESS)
    if refused:
        print(f"sim-bridge px4-lab: {refused}", file=sys.stderr, flush=True)
    stopping = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stopping.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    sys.setswitchinterval(2e-4)  # the NatNet thread must get the GIL on time, as in sim-bridge
    sitl: Px4Sitl | None = None
    server: NatNetServer | None = None
    truth: GroundTruthMocap | None = None
    try:
        if not args.rootfs:
            raise ConfigError("where is PX4 SITL? pass --rootfs DIR or set PX4_SITL_ROOTFS")
        options: Any = mocap_options(args)
        if not isinstance(options, MocapOptions):
            raise ConfigError("px4-lab serves mocap: --mocap none makes no lab")
        sitl = Px4Sitl(
            Path(args.rootfs), args.instance,
            lab_parameters(dict(args.param), vision=args.ekf == "vision", log=not args.no_log),
            log_path=Path(args.px4_log) if args.px4_log else None,
        )  # fmt: skip
        if not args.attach:
            sitl.start()
        server = NatNetServer(options)
        truth = GroundTruthMocap(sitl.truth_port, sitl.system_id, server, args.stand_at)
        truth.start()
        server.start()
    except (ConfigError, ConnectionError, OSError) as err:
        print(f"sim-bridge px4-lab: {err}", file=sys.stderr)
        for part in (truth, server):
            if part is not None:
                part.stop()
        if sitl is not None and not args.attach:
            sitl.stop()
        return 2
    print(
        f"sim-bridge px4-lab: PX4 SITL instance {sitl.instance} "
        f"({'attached' if args.attach else 'started'}); vehicle at udpin://127.0.0.1:"
        f"{sitl.api_port}; mocap {args.mocap} (data port {options.data_port}) from SIH ground "
        f"truth at {truth.stats.rate_hz:.0f} Hz",
        file=sys.stderr, flush=True,
    )  # fmt: skip
    deadline = math.inf if args.duration is None else time.monotonic() + args.duration
    while not stopping.wait(0.5) and time.monotonic() < deadline:
        if not args.attach and sitl.process is not None and sitl.process.poll() is not None:
            print("sim-bridge px4-lab: PX4 exited", file=sys.stderr)
            break
    truth.stop()
    server.stop()
    if not args.attach:
        sitl.stop()
    print(
        f"sim-bridge px4-lab: stopped; {truth.stats.samples} ground-truth samples, "
        f"{server.stats.frames_sent} mocap frames",
        file=sys.stderr,
    )
    return 0
