"""A campaign on a real two-node Ray cluster on this machine: a head and a second node,
each its own ``ray start --block`` process (a process group of raylet and workers) with
one CPU, loopback only; ``groundctl campaign --address`` drives them; the second node is
killed (SIGKILL to its whole process group) while flights are running on it. Its
flights are flown again on the head, none lost, none stored twice, and the store holds
what a single-node run of the same campaign stores."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from groundctl.bench.campaign.store import ResultStore

ROOT = Path(__file__).resolve().parents[2]
RAY = Path(sys.executable).with_name("ray")
GROUNDCTL = Path(sys.executable).with_name("groundctl")
CAMPAIGN = """
[campaign]
name = "cluster"
description = "the two-node test"
seed = 11
sampling = "grid"
seeds = 6
duration = 8.0

[factors]
controller = ["cfo-mcpcc", "px4-pid"]
gains = "mission"
mass_error = { low = -0.2, high = 0.2 }

[[arm]]
scenario = "wind-path"
wind_speed = [0.0, 4.0, 8.0]
"""
FLIGHTS = 2 * 3 * 6
KILL_AFTER = 6
RESULTS = ("status", "lost_control", "reason", "rmse_m", "rmse_x_m", "max_z_m", "phases",
           "events", "fhat_error_x")  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((NODE_IP, 0))
        return int(s.getsockname()[1])


NODE_IP = "127.0.0.2"
"""A loopback address Ray keeps: ``ray start`` swaps 127.0.0.1 for the machine's network
address whenever multi-node is allowed (and refuses a second node when it is not)."""


def _env() -> dict[str, str]:
    env = os.environ | {"RAY_USAGE_STATS_ENABLED": "0", "RAY_ADDRESS": ""}
    env.pop("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", None)
    return env


class Node:
    """One ``ray start --block``: a node of the cluster, in a process group of its own."""

    def __init__(self, args: list[str], temp: str, log: Path) -> None:
        common = ["--num-cpus=1", f"--node-ip-address={NODE_IP}", "--disable-usage-stats",
                  f"--temp-dir={temp}", "--block"]  # fmt: skip
        self.log = log.open("w")
        self.process = subprocess.Popen(
            [str(RAY), "start", *args, *common], env=_env(), stdout=self.log,
            stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip

    def kill(self) -> None:
        """SIGKILL to the node's every process at once: a machine that dies."""
        self._signal([self.process.pid, *_descendants(self.process.pid)], signal.SIGKILL)
        self.process.wait(timeout=30)

    def stop(self) -> None:
        """SIGTERM (Ray's own shut-down), then SIGKILL to whatever of it is left."""
        family = [self.process.pid, *_descendants(self.process.pid)]
        self._signal(family[:1], signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.process.wait(timeout=10)
        self._signal(family, signal.SIGKILL)
        self.process.wait(timeout=30)
        self.log.close()

    @staticmethod
    def _signal(pids: list[int], sig: signal.Signals) -> None:
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)


def _alive_nodes(address: str) -> int:
    probe = (
        f"import ray; ray.init(address={address!r}, logging_level='ERROR'); "
        f"print(sum(n['Alive'] and n['NodeManagerAddress'] == {NODE_IP!r} for n in ray.nodes()))"
    )
    run = subprocess.run([sys.executable, "-c", probe], env=_env(), capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    return int(run.stdout.strip().splitlines()[-1]) if run.returncode == 0 else 0


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[tuple[str, Node]]:
    temp = tempfile.mkdtemp(prefix="rc", dir="/tmp")  # Ray's socket paths must stay short
    port = _free_port()
    address = f"{NODE_IP}:{port}"
    head = Node(["--head", f"--port={port}", "--include-dashboard=false"], temp,
                tmp_path / "head.log")  # fmt: skip
    second: Node | None = None
    try:
        deadline = time.monotonic() + 120
        while _alive_nodes(address) < 1:
            assert time.monotonic() < deadline, (tmp_path / "head.log").read_text()
            time.sleep(1)
        second = Node([f"--address={address}"], temp, tmp_path / "second.log")
        while _alive_nodes(address) < 2:
            assert time.monotonic() < deadline, (tmp_path / "second.log").read_text()
            time.sleep(1)
        yield address, second
    finally:
        if second is not None:
            second.stop()
        head.stop()
        shutil.rmtree(temp, ignore_errors=True)


def _progress(lines: list[str]) -> int:
    """Flights stored so far, from the driver's progress lines (``cluster [##--] 7/36``)."""
    found = [re.search(r"\] (\d+)/\d+", line) for line in list(lines)]
    return max((int(m.group(1)) for m in found if m), default=0)


def _processes() -> dict[int, tuple[int, str]]:
    """pid → (parent pid, command line) of every process."""
    ps = subprocess.run(["ps", "-e", "-o", "pid=,ppid=,args="], capture_output=True, text=True)
    table = {}
    for line in ps.stdout.splitlines():
        pid, ppid, *args = line.split(None, 2)
        table[int(pid)] = (int(ppid), args[0] if args else "")
    return table


def _descendants(root: int) -> dict[int, str]:
    """The processes started, at any depth, by ``root`` (a node's raylet and its
    workers), with their command lines; Ray titles a worker by the task it runs."""
    table = _processes()
    found: dict[int, str] = {}
    frontier = [root]
    while frontier:
        parent = frontier.pop()
        for pid, (ppid, args) in table.items():
            if ppid == parent and pid not in found:
                found[pid] = args
                frontier.append(pid)
    return found


def _flying_on(node: Node) -> bool:
    return any("_fly_task" in args for args in _descendants(node.process.pid).values())


def _stored(folder: Path) -> dict[str, dict[str, object]]:
    store = ResultStore(folder, read_only=True)
    try:
        rows = store.rows()
    finally:
        store.close()
    return {r["flight_id"]: r for r in rows}


def test_a_campaign_survives_the_death_of_a_ray_node(
    cluster: tuple[str, Node], tmp_path: Path
) -> None:
    address, second = cluster
    spec = tmp_path / "cluster.toml"
    spec.write_text(CAMPAIGN)
    out = tmp_path / "on-cluster"
    driver = subprocess.Popen(
        [str(GROUNDCTL), "campaign", str(spec), "--address", address, "--out", str(out)],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
    )  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(driver.stdout or []), daemon=True)
    reader.start()
    # kill the second node once both have flown a few flights and one runs on it now
    deadline = time.monotonic() + 600
    while not (_progress(lines) >= KILL_AFTER and _flying_on(second)):
        assert driver.poll() is None, "".join(lines)
        assert time.monotonic() < deadline, "".join(lines)
        time.sleep(0.05)
    done_at_kill = _progress(lines)
    second.kill()
    driver.wait(timeout=900)
    reader.join(timeout=10)
    said = "".join(lines)
    assert driver.returncode == 0, said
    assert done_at_kill < FLIGHTS, said  # it died mid-campaign

    flown = _stored(out)
    assert len(flown) == FLIGHTS, said  # none lost (the primary key: none twice)
    workers = {str(r["worker"]).split(":")[1] for r in flown.values()}
    assert len(workers) == 2, said  # both nodes flew, the second until it died

    alone = tmp_path / "one-node"
    single = subprocess.run(
        [str(GROUNDCTL), "campaign", str(spec), "--workers", "1", "--out", str(alone)],
        env=_env(), capture_output=True, text=True, cwd=ROOT, timeout=900,
    )  # fmt: skip
    assert single.returncode == 0, single.stdout + single.stderr
    reference = _stored(alone)
    assert reference.keys() == flown.keys()
    for flight_id, row in reference.items():
        assert {k: row[k] for k in RESULTS} == {k: flown[flight_id][k] for k in RESULTS}
