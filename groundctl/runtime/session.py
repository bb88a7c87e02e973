"""``groundctl fly``: connect (or start sim-bridge in loopback), read the pose source,
forward mocap to the vehicle, fly the mission, land, report (DESIGN 7)."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from groundctl.control import stability
from groundctl.control.types import KnownModel
from groundctl.flight.core import TickRow
from groundctl.link.vehicle import TelemetryPoseSource, VehicleLink
from groundctl.link.vision import VisionForwarder
from groundctl.mission.schema import Mission
from groundctl.mission.vehicle_model import VehicleModel, load_vehicle_model
from groundctl.mocap.open import open_source
from groundctl.mocap.source import MocapSource
from groundctl.runtime.flight import (
    GATE_WAIT,
    FlightControls,
    FlightOptions,
    FlightResult,
    fly,
)
from labspec.frames import FrameConvention


def free_udp_ports(count: int) -> list[int]:
    """``count`` distinct free loopback UDP ports, below Linux's ephemeral range
    (32768–60999): a port picked by binding to 0 and released can be handed to the next
    socket that binds to 0 (the mocap client's, sim-bridge's) before MAVSDK binds it."""
    rng = random.SystemRandom()
    with contextlib.ExitStack() as stack:
        ports: list[int] = []
        while len(ports) < count:
            port = rng.randrange(20000, 32000)
            probe = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                continue
            if port not in ports:
                ports.append(port)
        return ports


@dataclass(frozen=True)
class SimBridgeLink:
    """How to reach a loopback sim-bridge."""

    mavlink: str
    """MAVSDK URL."""
    mocap: str | None
    """NatNet URL, None without mocap."""
    receipts_port: int
    """Where it reports each setpoint's arrival (:mod:`labspec.receipts`)."""


@contextlib.contextmanager
def sim_bridge(
    vehicle: str, mocap: bool = True, inner: str = "cfo", owner_pid: int | None = None
) -> Iterator[SimBridgeLink]:
    """sim-bridge in loopback with this vehicle and ``inner`` loop, which raises its own
    priority (it stands for a vehicle with a processor of its own: starved by other work
    on a loaded 2-core machine it fell behind real time and the flight lost control; its
    sockets and mocap thread sleep, so it takes no core it does not need). With
    ``mocap`` the vehicle fuses the NatNet pose groundctl forwards (EKF2_EV_CTRL 3). It
    stops by itself as soon as ``owner_pid`` (default: this process) has ended, even by
    SIGKILL."""
    api, command, data, receipts = free_udp_ports(4)
    args = [
        sys.executable, "-m", "sim_bridge.cli", "--quiet", "--vehicle", vehicle,
        "--inner", inner, "--mavlink", f"udpout:127.0.0.1:{api}", "--gcs", "none",
        "--parent-pid", str(owner_pid or os.getpid()),
        "--setpoint-receipts", f"127.0.0.1:{receipts}",
    ]  # fmt: skip
    if mocap:
        args += ["--mocap", f"natnet://127.0.0.1:{command}", "--mocap-data-port", str(data)]
        args += ["--param", "EKF2_EV_CTRL=3"]
    else:
        args += ["--mocap", "none"]
    process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        yield SimBridgeLink(
            f"udpin://127.0.0.1:{api}", f"natnet://127.0.0.1:{command}" if mocap else None, receipts
        )
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
        if process.returncode not in (0, -signal.SIGTERM) and process.stderr is not None:
            print(process.stderr.read().decode(errors="replace")[-2000:], file=sys.stderr)


@contextlib.asynccontextmanager
async def connect(url: str, timeout: float) -> AsyncIterator[Any]:
    """The first autopilot on ``url``, or ConnectionError saying what to check."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=timeout)
        if system is None:
            raise ConnectionError(
                f"no autopilot on {url} within {timeout:g} s: is the vehicle (or sim-bridge) "
                "running, sending to this port, and the URL udpin://HOST:PORT?"
            )
        yield system


LAB_ORIGIN = (47.397742, 8.545594, 0.0)
"""Where a mocap lab's local frame is on the globe, for a vehicle on vision alone (PX4's
default home). Altitude 0: EKF2 moves its local z by any change of the origin's altitude
(``Ekf::setAltOrigin``), which on vision heights would put the lab floor 488 m down."""


async def _set_origin(link: VehicleLink, timeout: float) -> None:
    """Once the autopilot's HEARTBEAT names it, tell it where the mocap frame is."""
    deadline = time.monotonic() + timeout
    while link.system_id is None:
        if time.monotonic() > deadline:
            raise ConnectionError(f"no HEARTBEAT from the autopilot within {timeout:g} s")
        await asyncio.sleep(0.05)
    link.set_global_origin(*LAB_ORIGIN)


@dataclass
class VehicleSession:
    """A connected vehicle with its pose source and mocap forwarding running."""

    system: Any
    link: VehicleLink
    source: MocapSource
    forwarder: VisionForwarder | None
    witness: MocapSource | None = None
    """Mocap beside a telemetry pose source: logged and scored, not flown on."""
    frame: FrameConvention | None = None
    """How the mocap's poses were read; None: no mocap."""

    def flight_options(self, options: FlightOptions) -> FlightOptions:
        """``options`` with what the gates need to know of this session."""
        return dataclasses.replace(options, frame=self.frame, forwarding=self.forwarder is not None)


@contextlib.asynccontextmanager
async def vehicle_session(
    connect_url: str,
    mocap_url: str | None,
    position_source: str,
    say: Callable[[str], None],
    timeout: float = 60.0,
    frame: FrameConvention | None = None,
    forward: bool = True,
) -> AsyncIterator[VehicleSession]:
    """Open mocap (if ``mocap_url``), connect, subscribe telemetry and forward mocap to
    the vehicle (50 Hz); the pose source is mocap or, with ``position_source``
    "telemetry", the vehicle's own estimate (fused from the forwarded mocap in a lab, from
    its GPS without mocap); ``frame``: how the mocap's poses become NED (default: Motive's
    Y up); ``forward`` False: another program forwards the mocap (and sets the origin).
    Everything is stopped again on the way out."""
    if position_source == "mocap" and mocap_url is None:
        raise ConnectionError("mocap is the pose source, but no mocap URL was given")
    mocap: MocapSource | None = None
    if mocap_url is not None:
        frame = frame or FrameConvention()
        mocap = open_source(mocap_url, "vehicle", frame)
        await mocap.start(timeout=timeout)
    try:
        async with connect(connect_url, timeout) as system:
            link = VehicleLink(system, say)
            link.start()
            await link.stream_attitude()
            forwarder = None
            if mocap is not None and forward:
                # The origin before any vision: an EKF2 that has started on vision heights
                # shifts its local frame by the origin's altitude when told it afterwards.
                await _set_origin(link, timeout)
                forwarder = VisionForwarder(
                    system, mocap, rate_hz=50.0, link_age=link.link_age,
                    say=lambda text: link.on_event(text),
                )  # fmt: skip
                forwarder.start()
            try:
                source: MocapSource
                if position_source == "telemetry":
                    await link.stream_position(stability.TELEMETRY_PATH.pose_rate_hz)
                    source = TelemetryPoseSource(link)
                    await source.start(timeout=timeout)
                else:
                    assert mocap is not None
                    source = mocap
                witness = mocap if source is not mocap else None
                yield VehicleSession(system, link, source, forwarder, witness,
                                     frame if mocap is not None else None)  # fmt: skip
            finally:
                if forwarder is not None:
                    await forwarder.stop()
                link.stop()
    finally:
        if mocap is not None:
            await mocap.stop()


async def run_flight(
    mission: Mission,
    model: KnownModel,
    connect_url: str,
    mocap_url: str | None,
    log_root: Path,
    options: FlightOptions,
    timeout: float = 60.0,
    progress: Any = None,
    controls: FlightControls | None = None,
    events: TextIO | None = None,
    frame: FrameConvention | None = None,
) -> FlightResult:
    """One flight: a :func:`vehicle_session` and :func:`fly` (whose gates wait for the
    vehicle to be ready)."""
    say = (
        (lambda text: print(f"  {text}", file=events, flush=True)) if events else (lambda _t: None)
    )
    async with vehicle_session(
        connect_url, mocap_url, options.position_source, say, timeout, frame
    ) as session:
        return await fly(
            mission, session.link, session.source, model, log_root,
            session.flight_options(options), controls, progress, session.witness,
        )  # fmt: skip


class ProgressLine:
    """Once a second while flying: mission time, error, pose rate, loop lateness."""

    def __init__(self, name: str, out: TextIO) -> None:
        self.name = name
        self.out = out
        self.next = 0.0
        self.worst_late = 0.0
        self.last_tick = time.monotonic()

    def __call__(self, tick: TickRow, total: float) -> None:
        t, sample, reference = tick.t, tick.sample, tick.reference
        rate = tick.pose_rate
        if sample is None:
            return
        now = time.monotonic()
        self.worst_late = max(self.worst_late, now - self.last_tick)
        self.last_tick = now
        if t < self.next:
            return
        self.next = math.floor(t) + 1.0  # on whole seconds of mission time
        error = float(((sample.position - reference.position) ** 2).sum() ** 0.5)
        altitude = -float(sample.position[2])
        print(
            f"  {self.name:<11} t {t:5.1f}/{total:4.1f} s  alt {altitude:5.2f} m  "
            f"error {error:6.3f} m  pose {rate:5.1f} Hz  "
            f"max tick gap {self.worst_late * 1e3:4.0f} ms",
            file=self.out,
            flush=True,
        )
        self.worst_late = 0.0


@dataclass(frozen=True)
class FlightSetup:
    """Where and how to fly (``groundctl fly``, ``groundctl identify``)."""

    sim: bool = False
    """Start sim-bridge in loopback for each flight."""
    connect_url: str = "udpin://127.0.0.1:14540"
    mocap_url: str | None = "natnet://127.0.0.1"
    """The mocap system; None: none (``--position-source telemetry`` on a vehicle with
    its own position, e.g. GPS)."""
    log_root: Path = Path("logs")
    position_source: str = "mocap"
    inner: str = "cfo"
    """sim-bridge's inner loop (``--sim``)."""
    sim_vehicle: str | None = None
    """sim-bridge's airframe (``--sim``), instead of the mission's."""
    vehicle_model: VehicleModel | None = None
    """What groundctl is told of the vehicle; default: the mission's vehicle file, or
    its simulated airframe."""
    force: bool = False
    tick: str = "auto"
    """How the control loop is driven (:attr:`FlightOptions.tick`)."""
    frame: FrameConvention | None = None
    """How the mocap's poses become NED (``--mocap-frame``, ``--mocap-yaw``)."""
    skip_gates: frozenset[str] = frozenset()
    gate_wait: float = GATE_WAIT
    ulog: bool = True


def known_vehicle(mission: Mission, setup: FlightSetup) -> tuple[KnownModel, VehicleModel | None]:
    """The outer loop's model and the vehicle file it came from (if any)."""
    from labspec.vehicle import load_vehicle

    chosen = setup.vehicle_model
    if chosen is None and mission.vehicle_model is not None:
        chosen = load_vehicle_model(mission.vehicle_model)
    if chosen is not None:
        return chosen.known_model(), chosen
    return load_vehicle(setup.sim_vehicle or mission.vehicle).known_model(), None


def fly_command(
    mission: Mission,
    setup: FlightSetup,
    controllers: list[str],
    out: TextIO = sys.stderr,
    excitation: Callable[[float], tuple[float, float, float]] | None = None,
) -> list[FlightResult]:
    """Fly ``mission`` once per controller; Ctrl-C aborts the current flight (hold, then
    land; after a yield it quits, sending nothing) and skips the rest, as does a yield."""
    model, vehicle_file = known_vehicle(mission, setup)
    loop_model = vehicle_file.attitude_loop if vehicle_file is not None else None
    if vehicle_file is not None:
        print(f"vehicle model {vehicle_file.source}: hover thrust "
              f"{vehicle_file.hover_thrust:.3f}"
              + (f"; attitude loop {loop_model.describe()}" if loop_model else ""),
              file=out, flush=True)  # fmt: skip
    results = []

    async def one(
        name: str, link_url: str, pose_url: str | None, receipts: int | None
    ) -> FlightResult:
        controls = FlightControls()
        loop = asyncio.get_running_loop()

        def on_interrupt() -> None:
            print("  Ctrl-C: abort", file=out, flush=True)
            controls.abort.set()

        loop.add_signal_handler(signal.SIGINT, on_interrupt)
        loop.add_signal_handler(signal.SIGTERM, on_interrupt)
        try:
            options = FlightOptions(
                name, setup.position_source, apply_disturbances=setup.sim,
                excitation=excitation, attitude_loop=loop_model, force=setup.force,
                tick=setup.tick, receipts_port=receipts, skip_gates=setup.skip_gates,
                gate_wait=setup.gate_wait, mission_file=mission.source, ulog=setup.ulog,
                model_file=vehicle_file.source if vehicle_file is not None else None,
            )  # fmt: skip
            return await run_flight(
                mission, model, link_url, pose_url, setup.log_root, options,
                progress=ProgressLine(name, out), controls=controls, events=out,
                frame=setup.frame,
            )  # fmt: skip
        finally:
            loop.remove_signal_handler(signal.SIGINT)
            loop.remove_signal_handler(signal.SIGTERM)

    for name in controllers:
        print(f"{mission.name}: flying {name}", file=out, flush=True)
        if setup.sim:
            mocap = setup.position_source == "mocap"
            airframe = setup.sim_vehicle or mission.vehicle
            with sim_bridge(airframe, mocap, setup.inner) as sim:
                result = asyncio.run(one(name, sim.mavlink, sim.mocap, sim.receipts_port))
        else:
            result = asyncio.run(one(name, setup.connect_url, setup.mocap_url, None))
        results.append(result)
        if result.outcome.kind == "aborted" or result.yielded:
            break
    return results
