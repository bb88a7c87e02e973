"""Loopback flights: ``sim-bridge`` as a subprocess on ports chosen per test, driven by
MAVSDK (``mavsdk.asyncio``) on the API link and pymavlink on the GCS link.

Everything waits for conditions with generous deadlines instead of sleeping, so the
tests hold on a loaded 2-core machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

import sim_bridge.mavlink  # noqa: F401  (selects MAVLink 2 before pymavlink loads)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Bridge:
    api_port: int
    gcs_port: int
    process: subprocess.Popen[bytes]
    log: Path

    def alive(self) -> bool:
        return self.process.poll() is None

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def _client(self, port: int, system: int) -> Any:
        conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=system, source_component=190,
            dialect="common",
        )  # fmt: skip
        if conn.wait_heartbeat(timeout=60) is None:
            raise AssertionError(f"no heartbeat from sim-bridge:\n{self.output()}")
        return conn

    def gcs(self) -> Any:
        """A pymavlink ground station on the GCS link (sysid 255, like QGC)."""
        return self._client(self.gcs_port, 255)

    def api(self) -> Any:
        """A pymavlink client on the API link instead of MAVSDK."""
        return self._client(self.api_port, 245)


@pytest.fixture
def start_bridge(tmp_path: Path) -> Iterator[Callable[..., Bridge]]:
    """sim-bridge processes as ``groundctl --sim`` starts them (at their own raised
    priority), stopped with SIGINT after the test."""
    bridges: list[Bridge] = []

    def start(*extra: str, api_port: int | None = None) -> Bridge:
        """sim-bridge sending its API link to ``api_port`` (default: a free port)."""
        api, gcs = api_port or free_udp_port(), free_udp_port()
        if "--mocap" not in extra:
            extra = ("--mocap", "none", *extra)
        log = tmp_path / f"sim-bridge-{len(bridges)}.log"
        command = [
            sys.executable, "-m", "sim_bridge.cli", "--mavlink", f"udpout:127.0.0.1:{api}",
            "--gcs", f"udpout:127.0.0.1:{gcs}", *extra,
        ]  # fmt: skip
        with log.open("wb") as out:
            process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
        bridge = Bridge(api, gcs, process, log)
        bridges.append(bridge)
        return bridge

    yield start
    for bridge in bridges:
        if bridge.alive():
            bridge.process.send_signal(signal.SIGINT)
            try:
                bridge.process.wait(15)
            except subprocess.TimeoutExpired:
                bridge.process.kill()
                bridge.process.wait()


def recv(
    conn: Any, kinds: str | list[str], timeout: float, where: Callable[[Any], bool] = lambda m: True
) -> Any:
    """The first message of ``kinds`` satisfying ``where`` within ``timeout`` s, or None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kinds, blocking=True, timeout=0.2)
        if msg is not None and where(msg):
            return msg
    return None


def command(conn: Any, cmd: int, *params: float, timeout: float = 5.0) -> Any:
    """Send COMMAND_LONG to the vehicle and return its COMMAND_ACK."""
    p = [*params, *[0.0] * (7 - len(params))]
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return recv(conn, "COMMAND_ACK", timeout, lambda m: m.command == cmd)


@contextlib.asynccontextmanager
async def mavsdk_system(port: int, timeout: float = 60.0) -> AsyncIterator[Any]:
    """MAVSDK (as a ground station) connected to the vehicle's API link."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=timeout)
        assert system is not None, "MAVSDK found no autopilot"
        yield system


async def first(stream: AsyncIterator[Any], where: Callable[[Any], bool], timeout: float) -> Any:
    """The first item of an async stream satisfying ``where``; fails after ``timeout``."""

    async def scan() -> Any:
        async with contextlib.aclosing(stream):  # type: ignore[type-var]
            async for item in stream:
                if where(item):
                    return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(scan(), timeout)


def run(coroutine: Any, timeout: float = 240.0) -> Any:
    return asyncio.run(asyncio.wait_for(coroutine, timeout))
