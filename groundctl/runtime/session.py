"""``groundctl fly``: connect (or start sim-bridge in loopback), read mocap, forward it,
fly the mission, land, report (DESIGN 7)."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import subprocess
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from groundctl.link.vision import VisionForwarder
from groundctl.mission.schema import Mission
from groundctl.mocap.natnet_client import MocapError
from groundctl.mocap.open import open_source
from groundctl.runtime.flight import FlightResult, fly


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def sim_bridge(mission: Mission) -> Any:
    """sim-bridge in loopback for this mission: (MAVSDK URL, mocap URL)."""
    api, command, data = free_udp_port(), free_udp_port(), free_udp_port()
    args = [
        sys.executable, "-m", "sim_bridge.cli", "--quiet", "--vehicle", mission.vehicle,
        "--mavlink", f"udpout:127.0.0.1:{api}", "--gcs", "none",
        "--mocap", f"natnet://127.0.0.1:{command}", "--mocap-data-port", str(data),
        "--param", "EKF2_EV_CTRL=3",
    ]  # fmt: skip
    process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        yield f"udpin://127.0.0.1:{api}", f"natnet://127.0.0.1:{command}"
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()


@contextlib.asynccontextmanager
async def connect(url: str, timeout: float) -> AsyncIterator[Any]:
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


async def run_flight(
    mission: Mission,
    model: Any,
    connect_url: str,
    mocap_url: str,
    log_root: Path,
    controller: str | None = None,
    timeout: float = 60.0,
    progress: Any = None,
) -> FlightResult:
    source = open_source(mocap_url, "vehicle")
    try:
        await source.start(timeout=timeout)
    except MocapError:
        raise
    try:
        async with connect(connect_url, timeout) as system:
            from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

            forwarder = VisionForwarder(system, source, rate_hz=50.0)
            forwarder.start()
            try:
                async for health in TelemetryAsync(system).subscribe_health():
                    if health.is_armable and health.is_local_position_ok:
                        break
                return await fly(
                    mission, system, source, model, log_root, controller, None, progress
                )
            finally:
                await forwarder.stop()
    finally:
        await source.stop()


def fly_command(
    mission: Mission,
    sim: bool,
    connect_url: str,
    mocap_url: str,
    log_root: Path,
    controllers: list[str],
) -> list[FlightResult]:
    from sim_bridge.dynamics.vehicle import load_vehicle

    model = load_vehicle(mission.vehicle).known_model()
    results = []
    for name in controllers:

        def progress(t: float, total: float, p: Any, r: Any, name: str = name) -> None:
            if abs(t - round(t)) < 0.006:
                error = float(((p - r) ** 2).sum() ** 0.5)
                print(
                    f"  {name:<11} t {t:5.1f}/{total:4.1f} s  error {error:6.3f} m", file=sys.stderr
                )

        if sim:
            with sim_bridge(mission) as (link, mocap):
                results.append(
                    asyncio.run(
                        run_flight(mission, model, link, mocap, log_root, name, progress=progress)
                    )
                )
        else:
            results.append(
                asyncio.run(
                    run_flight(
                        mission, model, connect_url, mocap_url, log_root, name, progress=progress
                    )
                )
            )
    return results
