"""End-to-end latency and loop timing on this machine, in loopback (``groundctl bench
--latency``): what a pose's way to the vehicle costs, with the floor under it.

- The floor, measured in the same run: a bare loopback UDP echo to another process (half
  its round trip: the one-way cost of a datagram between two processes here), MAVSDK's own
  ``set_attitude`` (the hand-off's cost, on a connected sim-bridge), and a 100 Hz
  deadline loop with nothing else running, both on asyncio's own timer and on
  :class:`~groundctl.runtime.timing.DeadlineTimer`; and the ground side's own work for
  one pose, in-process, back to back and each after a pose period asleep (what this
  machine's caches make of code that last ran a period ago).
- Flights: ``missions/circle.toml`` on sim-bridge, once ticking on mocap and once at the
  mission's fixed rate, with their mocap → setpoint and setpoint → vehicle percentiles,
  loop lateness, overruns and tracking error, from each flight's own metrics.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.runtime.timing import DeadlineTimer

ECHO_SERVER = """
import socket, sys
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
print(sock.getsockname()[1], flush=True)
while True:
    data, address = sock.recvfrom(2048)
    if data == b"stop":
        break
    sock.sendto(data, address)
"""


POSE_PERIOD = 1.0 / 120.0
"""s between poses of the loopback mocap stream (120 Hz)."""


@dataclass(frozen=True)
class Percentiles:
    p50_ms: float
    p99_ms: float
    max_ms: float
    samples: int

    @classmethod
    def of(cls, seconds: list[float] | np.ndarray) -> Percentiles:
        values = np.asarray(seconds, dtype=float) * 1e3
        if len(values) == 0:
            return cls(float("nan"), float("nan"), float("nan"), 0)
        p50, p99, peak = np.percentile(values, [50, 99, 100])
        return cls(float(p50), float(p99), float(peak), len(values))


def udp_one_way(count: int = 2000) -> Percentiles:
    """Half the round trip of a 64-byte datagram to an echo in another process."""
    server = subprocess.Popen(
        [sys.executable, "-c", ECHO_SERVER], stdout=subprocess.PIPE, text=True
    )
    try:
        assert server.stdout is not None
        port = int(server.stdout.readline())
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(1.0)
            sock.connect(("127.0.0.1", port))
            payload = bytes(64)
            halves = []
            for i in range(count + 50):
                start = time.perf_counter()
                sock.send(payload)
                sock.recv(2048)
                if i >= 50:  # the first ones warm the path
                    halves.append((time.perf_counter() - start) / 2)
                time.sleep(0.001)
            sock.send(b"stop")
        return Percentiles.of(halves)
    finally:
        with contextlib.suppress(subprocess.TimeoutExpired):
            server.wait(2)
        server.kill()


async def deadline_lateness(duration: float, precise: bool, rate_hz: float = 100.0) -> Percentiles:
    """How late a ``rate_hz`` deadline loop wakes, on asyncio's timer or the precise one."""
    timer = DeadlineTimer()
    period = 1.0 / rate_hz
    late = []
    deadline = time.monotonic() + period
    try:
        for _ in range(round(duration * rate_hz)):
            if precise:
                await timer.sleep_until(deadline)
            else:
                await asyncio.sleep(deadline - time.monotonic())
            late.append(max(0.0, time.monotonic() - deadline))
            deadline += period
    finally:
        timer.close()
    return Percentiles.of(late)


async def set_attitude_cost(count: int = 2000) -> Percentiles:
    """MAVSDK's ``set_attitude`` on a connected loopback sim-bridge (not armed: the call
    stores the setpoint and sends it, as in flight)."""
    from groundctl.control.types import AttitudeThrustSetpoint
    from groundctl.link.vehicle import VehicleLink
    from groundctl.runtime.session import connect, sim_bridge

    with sim_bridge("standard", mocap=False) as sim:
        async with connect(sim.mavlink, 60.0) as system:
            link = VehicleLink(system, lambda _text: None)
            costs = []
            for i in range(count + 50):
                setpoint = AttitudeThrustSetpoint(0.001 * (i % 7), 0.0, 0.0, 0.3 + 1e-4 * (i % 11))
                start = time.perf_counter()
                link.send(setpoint)
                if i >= 50:
                    costs.append(time.perf_counter() - start)
                await asyncio.sleep(0.002)
            return Percentiles.of(costs)


def pose_work(period: float, asleep: bool, count: int = 600) -> Percentiles:
    """The ground side's own work for one pose, in-process, on the circle: frame map,
    tracker, the flight core's tick (authority, guard, reference, cfo-mcpcc's command)
    and its settle, run back to back or each after sleeping one pose ``period`` (as in
    flight). On a VM the second is several times the first: code that last ran a period
    ago runs from cold caches, so the machine, not the work, sets most of mocap →
    setpoint."""
    from groundctl.bench.design_model import STANDARD_VEHICLE
    from groundctl.control.registry import make_controller
    from groundctl.flight.core import FlightCore, FlightPlan, Phase, VehicleStatus
    from groundctl.mission.schema import load_mission
    from groundctl.mocap.source import PoseTracker
    from labspec.frames import FrameConvention

    mission = load_mission(Path(__file__).resolve().parents[2] / "missions" / "circle.toml")
    trajectory = mission.trajectory()
    convention, tracker = FrameConvention("motive-y-up"), PoseTracker("circle")
    controller = make_controller("cfo-mcpcc", STANDARD_VEHICLE, period)
    bounds = (0.25 * period, 2.5 * period)
    hover = STANDARD_VEHICLE.hover_thrust
    plan = FlightPlan.for_mission(mission, 1.0 / period, hover, on_mocap=True, step_bounds=bounds)
    core = FlightCore(plan, controller, time.perf_counter)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    costs = []
    for n in range(count + 50):
        t = n * period
        position, attitude = convention.from_ned(trajectory.at(t).position, level)
        if asleep:
            time.sleep(period)
        start = time.perf_counter()
        p, q = convention.to_ned(position, attitude)
        now = time.monotonic()
        sample = tracker.add(p, q, True, now, t)
        mode = "OFFBOARD" if core.phase == Phase.MISSION else "HOLD"
        acts = core.tick(now, sample, 1.0 / period, VehicleStatus(True, mode, True, 0.0, level))
        core.settle()
        for command in acts.commands:  # answered at once: the flight starts at the first pose
            core.answered(command, True, "SUCCESS", now)
        if n >= 50:
            costs.append(time.perf_counter() - start)
    return Percentiles.of(costs)


@dataclass(frozen=True)
class LatencyFlight:
    tick: str
    completed: bool
    rmse_m: float
    mocap_to_setpoint_p50_ms: float
    mocap_to_setpoint_p99_ms: float
    setpoint_to_vehicle_p50_ms: float
    setpoint_to_vehicle_p99_ms: float
    loop_late_p50_ms: float
    loop_late_p99_ms: float
    loop_overruns: int
    ticks: int


def fly_circle(tick: str, log_root: Path) -> LatencyFlight:
    """``missions/circle.toml`` with cfo-mcpcc on a loopback sim-bridge."""
    from groundctl.mission.schema import load_mission
    from groundctl.runtime.session import FlightSetup, fly_command

    mission = load_mission(Path(__file__).resolve().parents[2] / "missions" / "circle.toml")
    setup = FlightSetup(sim=True, log_root=log_root, tick=tick)
    (result,) = fly_command(mission, setup, ["cfo-mcpcc"], out=io.StringIO())
    m: dict[str, Any] = result.metrics
    return LatencyFlight(
        tick, result.completed, m["rmse_m"], m["mocap_to_setpoint_p50_ms"],
        m["mocap_to_setpoint_p99_ms"], m["setpoint_to_vehicle_p50_ms"],
        m["setpoint_to_vehicle_p99_ms"], m["loop_late_p50_ms"], m["loop_late_p99_ms"],
        m["loop_overruns"], m["ticks"],
    )  # fmt: skip


@dataclass(frozen=True)
class LatencyReport:
    udp_one_way: Percentiles
    set_attitude: Percentiles
    asyncio_deadlines: Percentiles
    precise_deadlines: Percentiles
    pose_work_warm: Percentiles
    pose_work_asleep: Percentiles
    flights: list[LatencyFlight]


def measure_latency(idle_seconds: float = 10.0) -> LatencyReport:
    """Everything above, in this order (the idle measurements before any flight)."""
    udp = udp_one_way()
    coarse = asyncio.run(deadline_lateness(idle_seconds, precise=False))
    precise = asyncio.run(deadline_lateness(idle_seconds, precise=True))
    handoff = asyncio.run(set_attitude_cost())
    warm, asleep = pose_work(POSE_PERIOD, False), pose_work(POSE_PERIOD, True)
    with tempfile.TemporaryDirectory() as folder:
        flights = [fly_circle(tick, Path(folder)) for tick in ("mocap", "fixed")]
    return LatencyReport(udp, handoff, coarse, precise, warm, asleep, flights)


def format_latency(report: LatencyReport) -> str:
    def row(name: str, p: Percentiles) -> str:
        return f"| {name} | {p.p50_ms:.3f} | {p.p99_ms:.3f} | {p.max_ms:.3f} | {p.samples} |"

    lines = [
        "Floor (measured in this run)\n",
        "| what | p50 ms | p99 ms | max ms | samples |",
        "|---|---|---|---|---|",
        row("loopback UDP, one way (half an echo's round trip)", report.udp_one_way),
        row("MAVSDK set_attitude (the hand-off)", report.set_attitude),
        row("100 Hz deadlines, asyncio.sleep, idle: lateness", report.asyncio_deadlines),
        row("100 Hz deadlines, DeadlineTimer, idle: lateness", report.precise_deadlines),
        row(
            "a pose's work in-process (map, tracker, the core's tick and settle), back to back",
            report.pose_work_warm,
        ),
        row("the same, each after a pose period (8.3 ms) asleep", report.pose_work_asleep),
        "",
        "Loopback circle flights (`missions/circle.toml`, cfo-mcpcc, sim-bridge, `--sim`)\n",
        "| tick | mocap → setpoint p50 / p99 ms | setpoint → vehicle p50 / p99 ms | "
        "loop lateness p50 / p99 ms | overruns / ticks | RMSE m | result |",
        "|---|---|---|---|---|---|---|",
    ]
    for f in report.flights:
        lines.append(
            f"| {f.tick} | {f.mocap_to_setpoint_p50_ms:.3f} / {f.mocap_to_setpoint_p99_ms:.3f} | "
            f"{f.setpoint_to_vehicle_p50_ms:.3f} / {f.setpoint_to_vehicle_p99_ms:.3f} | "
            f"{f.loop_late_p50_ms:.2f} / {f.loop_late_p99_ms:.2f} | {f.loop_overruns} / "
            f"{f.ticks} | {f.rmse_m:.4f} | {'completed' if f.completed else 'LOST'} |"
        )
    lines.append(
        "\nOn mocap ticks, lateness is a pose's wait from its arrival to its tick; at a "
        "fixed rate, a tick's from its deadline (and mocap → setpoint includes the pose's "
        "wait for the next tick). Every flight goes through the flight core "
        "(`groundctl.flight`): mocap → setpoint is the pose's way through it to MAVSDK."
    )
    return "\n".join(lines)
