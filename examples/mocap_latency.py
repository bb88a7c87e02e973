"""Measure the mocap path on loopback: sim-bridge's NatNet stream → our client →
VISION_POSITION_ESTIMATE through MAVSDK. Prints the received rate, the inter-arrival
jitter and the receive → forwarded latency (p50/p99) for each mocap rate.

    .venv/bin/python examples/mocap_latency.py [120 360 ...]
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundctl.link.vision import VisionForwarder
from groundctl.mocap.natnet_client import NatNetSource
from tests.e2e.conftest import free_udp_port, mavsdk_system


async def measure(rate: float, seconds: float = 10.0) -> None:
    api, command, data = free_udp_port(), free_udp_port(), free_udp_port()
    bridge = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge.cli", "--quiet", "--gcs", "none",
         "--mavlink", f"udpout:127.0.0.1:{api}", "--mocap", f"natnet://127.0.0.1:{command}",
         "--mocap-data-port", str(data), "--mocap-rate", str(rate), "--param", "EKF2_EV_CTRL=3"],
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        source = NatNetSource("127.0.0.1", "vehicle", command)
        await source.start(timeout=60)
        arrivals: list[float] = []
        source.tracker.listeners.append(lambda sample: arrivals.append(sample.received))
        async with mavsdk_system(api) as system:
            forwarder = VisionForwarder(system, source, rate_hz=50.0)
            forwarder.start()
            await asyncio.sleep(1.0)
            arrivals.clear()
            forwarder.stats.latency.clear()  # type: ignore[union-attr]
            began, sent_before = time.monotonic(), forwarder.stats.sent
            await asyncio.sleep(seconds)
            elapsed = time.monotonic() - began
            forwarded = (forwarder.stats.sent - sent_before) / elapsed
            await forwarder.stop()
        gaps = np.diff(arrivals)
        deviation = np.abs(gaps - 1.0 / rate) * 1e3
        latency = np.array(forwarder.stats.latency) * 1e3
        print(
            f"{rate:5.0f} Hz: received {len(arrivals) / elapsed:7.2f} Hz, jitter |Δt − T| "
            f"p50 {np.percentile(deviation, 50):.3f} ms p99 {np.percentile(deviation, 99):.3f} ms; "
            f"forwarded {forwarded:.1f} Hz, receive → sent latency "
            f"p50 {np.percentile(latency, 50):.3f} ms p99 {np.percentile(latency, 99):.3f} ms"
        )
        await source.stop()
    finally:
        bridge.terminate()
        bridge.wait(10)


if __name__ == "__main__":
    for value in sys.argv[1:] or ["120", "360"]:
        asyncio.run(measure(float(value)))
