"""Fly a mission offboard (DESIGN 6): newest mocap sample → state → reference →
controller → attitude-thrust setpoint through MAVSDK, at a fixed deadline-scheduled
rate, under a guard that is independent of the mission.

On a guard event the loop stops streaming (``offboard.stop()``: PX4 holds), waits
``land_after_hold`` and lands; on any exception it stops offboard too, so PX4's own
failsafe can act (MAVSDK would otherwise keep re-sending the last setpoint at 20 Hz).
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.control.registry import controller_spec, make_controller
from groundctl.control.rotations import euler_from_quat
from groundctl.control.types import KnownModel, Reference, VehicleState
from groundctl.logs.metrics import tracking_metrics
from groundctl.logs.writer import FlightLog, read_ticks
from groundctl.mission.schema import GuardLimits, Mission
from groundctl.mocap.source import MocapSource, PoseSample


def guard_reason(
    limits: GuardLimits, sample: PoseSample | None, now: float, tick_late: float, mocap_rate: float
) -> str | None:
    """Why the flight must stop now, or None. Pure: every input is given."""
    if sample is None:
        return "no mocap sample"
    age = now - sample.received
    if age > limits.mocap_timeout:
        limit = limits.mocap_timeout * 1e3
        return f"mocap stale: newest sample {age * 1e3:.0f} ms old (limit {limit:.0f})"
    low, high = limits.mocap_rate_window
    if mocap_rate > 0 and not low <= mocap_rate <= high:
        return f"mocap rate {mocap_rate:.0f} Hz outside [{low:g}, {high:g}]"
    p = sample.position
    lo, hi = np.array(limits.geofence_min), np.array(limits.geofence_max)
    if np.any(p < lo) or np.any(p > hi):
        return f"geofence: position {np.round(p, 2).tolist()} outside {list(lo)}..{list(hi)}"
    altitude = -float(p[2])
    if altitude > limits.max_altitude:
        return f"altitude {altitude:.2f} m above {limits.max_altitude:g}"
    roll, pitch, _ = euler_from_quat(sample.attitude)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))
    if tilt > limits.max_tilt_deg:
        return f"tilt {tilt:.0f}° above {limits.max_tilt_deg:g}°"
    if tick_late > limits.late_loop:
        return f"control loop {tick_late * 1e3:.0f} ms late"
    return None


@dataclass
class FlightResult:
    completed: bool
    reason: str
    folder: Path
    metrics: dict[str, Any] = field(default_factory=dict)


async def fly(
    mission: Mission,
    system: Any,
    source: MocapSource,
    model: KnownModel,
    log_root: Path,
    controller_name: str | None = None,
    abort: asyncio.Event | None = None,
    progress: Any = None,
) -> FlightResult:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import Offboard

    # The setpoint call itself is a non-blocking store-and-send in MAVSDK's C core; the
    # asyncio wrapper hops through a thread pool, which stalled ticks by 60–100 ms.
    setpoint_sink = Offboard(system._system)

    name = controller_name or mission.controller
    config = mission.controller_config if name == mission.controller else None
    rate = mission.rate_hz or controller_spec(name).rate_hz
    dt = 1.0 / rate
    controller = make_controller(name, model, dt, config)
    action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
    log = FlightLog(log_root, f"{mission.name}-{name}")
    log.event(f"mission {mission.source}, controller {name} at {rate:g} Hz")
    guard = mission.guard
    streaming = False
    try:
        sample = source.latest()
        if sample is None:
            raise RuntimeError("no mocap sample: is the mocap stream running?")
        start = (float(sample.position[0]), float(sample.position[1]), 0.0)
        trajectory = mission.trajectory(start)
        state = VehicleState(sample.position, sample.velocity, sample.attitude)
        controller.reset(state, trajectory.at(0.0))
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
        await action.arm()
        log.event("armed")
        await offboard.start()
        streaming = True
        log.event("offboard started")
        began = time.monotonic()
        deadline = began
        reason = None
        while True:
            now = time.monotonic()
            t = now - began
            if t > trajectory.duration:
                break
            if abort is not None and abort.is_set():
                reason = "operator abort"
                break
            sample = source.latest()
            stats = source.stats()
            late = max(0.0, now - deadline)
            reason = guard_reason(guard, sample, now, late if t > 1.0 else 0.0, stats.rate_hz)
            if reason is not None:
                break
            assert sample is not None
            reference: Reference = trajectory.at(t)
            if hasattr(controller, "in_air"):  # PX4-PID's hover-thrust estimator gate
                controller.in_air = t > 1.0 and float(sample.position[2]) < -0.1
            state = VehicleState(sample.position, sample.velocity, sample.attitude)
            tick = time.perf_counter_ns()
            out = controller.step(dt, state, reference)
            step_us = (time.perf_counter_ns() - tick) / 1e3
            sp = out.setpoint
            roll_d, pitch_d, yaw_d = (math.degrees(a) for a in (sp.roll, sp.pitch, sp.yaw))
            setpoint_sink.set_attitude(Attitude(roll_d, pitch_d, yaw_d, sp.thrust))
            roll, pitch, yaw = euler_from_quat(sample.attitude)
            log.tick(
                [t, now - sample.received, *map(float, sample.position),
                 *map(float, sample.velocity), roll, pitch, yaw,
                 *map(float, reference.position), *map(float, reference.velocity),
                 *map(float, out.internals.f_hat), sp.roll, sp.pitch, sp.yaw, sp.thrust,
                 int(sp.tilt_limited), int(sp.thrust_limited), late, step_us]
            )  # fmt: skip
            if progress is not None:
                progress(t, trajectory.duration, sample.position, reference.position)
            deadline += dt
            await asyncio.sleep(max(0.0, deadline - time.monotonic()))
        if reason is None:
            log.event("trajectory complete: landing")
            await offboard.stop()
            streaming = False
            await action.land()
        else:
            log.event(f"GUARD: {reason}: hold, then land in {guard.land_after_hold:g} s")
            await offboard.stop()
            streaming = False
            await asyncio.sleep(guard.land_after_hold)
            await action.land()
        async for armed in telemetry.subscribe_armed():
            if not armed:
                break
        log.event("landed and disarmed")
        ticks = read_ticks(log.folder)
        times = np.array(ticks["t"])
        position = np.column_stack([ticks["x"], ticks["y"], ticks["z"]])
        reference_p = np.column_stack([ticks["ref_x"], ticks["ref_y"], ticks["ref_z"]])
        late_s = np.array(ticks["tick_late"])
        metrics = tracking_metrics(
            times, position, reference_p, (0.0, float(times[-1]) if len(times) else 0.0)
        )
        metrics |= {
            "controller": name,
            "mission": mission.name,
            "lost_control": reason is not None,
            "reason": reason or "completed",
            "loop_rate_hz": rate,
            "loop_late_p50_ms": float(np.percentile(late_s, 50) * 1e3) if len(late_s) else math.nan,
            "loop_late_p99_ms": float(np.percentile(late_s, 99) * 1e3) if len(late_s) else math.nan,
        }
        log.write_json("metrics.json", metrics)
        return FlightResult(reason is None, reason or "completed", log.folder, metrics)
    finally:
        if streaming:  # an exception mid-offboard: let PX4's failsafe take over
            try:
                await offboard.stop()
            except Exception:  # the link may be gone; nothing else to do
                log.event("offboard stop failed after an error")
        log.close()
