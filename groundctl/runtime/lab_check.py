"""``groundctl lab-check``: the lab's set-up against the vehicle, before any flight. It
never arms.

With the vehicle on the ground it compares the mocap with PX4's attitude, position and
magnetometer (the gates' frame search, :func:`groundctl.flight.gates.frame_fix`; the
mocap world's heading from north, :mod:`groundctl.mocap.alignment`) and PX4's EKF2
settings with :data:`labspec.lab_params.VISION_LAB`; then, while the operator turns the
vehicle by hand (it says when and how), it measures how much later the mocap shows a
motion than PX4's own attitude estimate does (EKF2_EV_DELAY) and how the rigid body sits
on the vehicle. It prints the options and parameters that fix what it found.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundctl.control.rotations import euler_from_quat
from groundctl.flight.gates import (
    FLOOR_TOLERANCE,
    POSITION_TOLERANCE,
    attitude_difference,
    frame_fix,
    frame_option,
)
from groundctl.mocap import alignment
from groundctl.mocap.source import PoseSample
from labspec.frames import FrameConvention
from labspec.lab_params import VISION_LAB

HEADING_HINT = 20.0
"""deg of the mocap world's turn from the magnetometer's north beyond which lab-check
says to undo it (a magnetometer indoors is good to tens of degrees)."""
TURN_HOW = (
    "pick the vehicle up and, over the next {turn:g} s: tilt it right and left about 20° "
    "(roll), then nose up and down about 20° (pitch), then turn it about 60° each way "
    "(yaw), then put it back down where it stood"
)


@dataclass
class Recording:
    """What lab-check collects: mocap poses on arrival, PX4's attitude on its own clock
    (µs since boot) and on arrival, its magnetometer, its local position."""

    poses: list[PoseSample] = field(default_factory=list)
    attitudes: list[tuple[float, float, np.ndarray]] = field(default_factory=list)
    """(arrival monotonic s, PX4 boot s, [w, x, y, z])."""
    fields: list[tuple[float, np.ndarray]] = field(default_factory=list)
    """(PX4 boot s, magnetic field FRD, gauss)."""
    estimates: list[tuple[float, np.ndarray]] = field(default_factory=list)
    """(monotonic s, PX4's local position NED) at each pose."""

    def since(self, start: float) -> Recording:
        """What arrived from ``start`` (monotonic s) on."""
        return Recording(
            [p for p in self.poses if p.received >= start],
            [a for a in self.attitudes if a[0] >= start],
            list(self.fields),
            [e for e in self.estimates if e[0] >= start],
        )


def _vehicle_attitude_at(rec: Recording, times: np.ndarray, to_monotonic: Any) -> list[np.ndarray]:
    """PX4's attitude nearest each of ``times`` on its own clock mapped onto ours."""
    stamps = to_monotonic(np.array([a[1] for a in rec.attitudes]))
    index = np.clip(np.searchsorted(stamps, times), 0, len(stamps) - 1)
    return [rec.attitudes[int(i)][2] for i in index]


def still_report(
    rec: Recording, frame: FrameConvention, declination: float, to_monotonic: Any
) -> tuple[list[str], list[str], float]:
    """(lines, options, the mocap's heading from north in deg: the world's turn less the
    rigid body's, NaN without a magnetometer): the vehicle on the ground."""
    lines: list[str] = []
    options: list[str] = []
    turned = math.nan
    if not rec.poses or not rec.attitudes:
        return ["no mocap or no PX4 attitude heard: nothing to compare"], options, turned
    pose = rec.poses[len(rec.poses) // 2]
    times = np.array([p.received for p in rec.poses])
    vehicle = _vehicle_attitude_at(rec, times, to_monotonic)
    middle = vehicle[len(vehicle) // 2]
    diff = attitude_difference(pose.attitude, middle)
    lines.append(f"attitude: mocap − PX4 roll {diff.roll:+.1f}°, pitch {diff.pitch:+.1f}°, "
                 f"yaw {diff.yaw:+.1f}°")  # fmt: skip
    height = -float(pose.position[2])
    lines.append(f"position: N, E, D = {', '.join(f'{v:+.3f}' for v in pose.position)} m "
                 f"({height:+.2f} m above the mocap's floor)")  # fmt: skip
    on_floor = abs(height) <= FLOOR_TOLERANCE
    fix = None if diff.level_ok and on_floor else frame_fix(frame, pose, middle, None, landed=True)
    if fix is not None and fix.name != frame.name:
        lines.append(f"up axis: {fix.cause}")
        options.append(f"--mocap-frame {fix.name}")
    elif not (diff.level_ok and on_floor):
        lines.append(
            "up axis: no convention makes the mocap level and on the floor with "
            "the vehicle: the rigid body's alignment, or the mocap's ground plane"
        )
    else:
        lines.append(f"up axis: right ({frame.name}: level with PX4, on the floor)")
    if rec.estimates:
        apart = float(np.linalg.norm(rec.estimates[-1][1] - rec.poses[-1].position))
        verdict = (
            "agrees" if apart <= POSITION_TOLERANCE else "DISAGREES: see groundctl fly's gates"
        )
        lines.append(f"PX4's position: {apart:.3f} m from the mocap ({verdict})")
    if rec.fields:
        boots = np.array([f[0] for f in rec.fields])
        magnetic = []
        for p, q in zip(rec.poses[::10], vehicle[::10], strict=True):
            arrival = p.received
            k = int(np.clip(np.searchsorted(to_monotonic(boots), arrival), 0, len(boots) - 1))
            magnetic.append(alignment.magnetic_heading(q, rec.fields[k][1]))
        yaws = [math.degrees(euler_from_quat(p.attitude)[2]) for p in rec.poses[::10]]
        heading = alignment.world_heading(yaws, magnetic, declination)
        turned = heading.world_yaw_deg + math.degrees(frame.yaw_offset)
        lines.append(f"heading: the mocap's north is {turned:+.0f}° from the magnetometer's "
                     f"(declination {declination:+g}°; spread {heading.spread_deg:.1f}°; indoors "
                     "steel can bend it by tens of degrees: check with a compass)")  # fmt: skip
    return lines, options, turned


def turn_report(
    rec: Recording, frame: FrameConvention, forward_delay: float, to_monotonic: Any
) -> tuple[list[str], list[str], float]:
    """(lines, options, EV delay ms or NaN): while the vehicle was turned by hand."""
    if len(rec.poses) < 100 or len(rec.attitudes) < 100:
        return ["the turn: too little heard to judge"], [], math.nan
    mocap_times = np.array([p.received for p in rec.poses])
    mocap_tilts = np.array([alignment.tilt_deg(p.attitude) for p in rec.poses])
    boots = np.array([a[1] for a in rec.attitudes])
    vehicle_times = to_monotonic(boots)
    vehicle_tilts = np.array([alignment.tilt_deg(a[2]) for a in rec.attitudes])
    lag = alignment.delay(mocap_times, mocap_tilts, vehicle_times, vehicle_tilts)
    if lag is None:
        return [f"the turn: the vehicle was not tilted (at least {alignment.MIN_TILT_SWING:g}° "
                "needed): run lab-check again and turn it"], [], math.nan  # fmt: skip
    lines = [f"delay: the mocap shows a motion {lag.seconds * 1e3:.0f} ms after PX4's own "
             f"attitude does (correlation {lag.correlation:.3f}, tilt swing "
             f"{lag.swing_deg:.0f}°); groundctl forwards it {forward_delay * 1e3:.0f} ms "
             "after it arrives"]  # fmt: skip
    ev_delay = (lag.seconds + forward_delay) * 1e3
    options: list[str] = []
    vehicle = _vehicle_attitude_at(rec, mocap_times - lag.seconds, to_monotonic)
    body = alignment.body_alignment([p.attitude for p in rec.poses], vehicle)
    if body is None:
        lines.append("body alignment: the turn did not tilt it about two axes: cannot tell")
    else:
        roll, pitch, yaw = body.euler_deg
        lines.append(f"body alignment: the rigid body is turned roll {roll:+.1f}°, pitch "
                     f"{pitch:+.1f}°, yaw {yaw:+.1f}° on the vehicle (residual "
                     f"{body.residual_deg:.1f}° over {body.pairs} turns)")  # fmt: skip
        if abs(roll) > 5.0 or abs(pitch) > 5.0:
            lines.append("  not a turn about down: re-create the rigid body with the vehicle "
                         "level, or check the mocap's up axis")  # fmt: skip
        elif abs(yaw) > 5.0:
            options.append(f"--mocap-body-yaw {round(yaw):d}")
    return lines, options, ev_delay


def parameter_report(params: dict[str, tuple[float, bool]], ev_delay: float) -> list[str]:
    """PX4's EKF2 settings against the lab's, EKF2_EV_DELAY against the delay measured
    (within 5 ms; not judged without a turn)."""
    lines, differ = [], []
    for p in VISION_LAB:
        have = params.get(p.name)
        if have is None:
            lines.append(f"  {p.name:<17} not on this vehicle")
            continue
        if p.name == "EKF2_EV_DELAY":
            if math.isnan(ev_delay):
                lines.append(f"  {p.name:<17} {have[0]:g} (not judged: the vehicle was not turned)")
                continue
            want, same = round(ev_delay), abs(have[0] - ev_delay) <= 5.0
        else:
            want, same = p.value, abs(have[0] - p.value) < 1e-6
        lines.append(f"  {p.name:<17} {have[0]:g}" + ("" if same else f" (the lab's: {want:g})"))
        if not same:
            differ.append(f"param set {p.name} {want:g}")
    if differ:
        lines.append(f"EKF2 differs from the lab's in {len(differ)}: in PX4's shell (or QGC): "
                     f"{'; '.join(differ)}; then reboot (groundctl lab-params --connect URL "
                     "--set sets all but the delay)")  # fmt: skip
    else:
        lines.append("EKF2: set up for the lab")
    return lines


async def collect(system: Any, source: Any, link: Any, rec: Recording, seconds: float) -> None:
    """Record for ``seconds`` (poses, PX4's attitude and magnetometer)."""
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    telemetry = TelemetryAsync(system)

    async def attitudes() -> None:
        async for q in telemetry.subscribe_attitude_quaternion():
            rec.attitudes.append((time.monotonic(), q.timestamp_us * 1e-6,
                                  np.array([q.w, q.x, q.y, q.z])))  # fmt: skip

    async def fields() -> None:
        async for imu in telemetry.subscribe_imu():
            m = imu.magnetic_field_frd
            field = np.array([m.forward_gauss, m.right_gauss, m.down_gauss])
            rec.fields.append((imu.timestamp_us * 1e-6, field))

    def on_pose(sample: PoseSample) -> None:
        rec.poses.append(sample)
        estimate = link.status(sample.received).estimate
        if estimate is not None:
            rec.estimates.append((sample.received, estimate))

    tasks = [asyncio.ensure_future(attitudes()), asyncio.ensure_future(fields())]
    unsubscribe = source.on_pose(on_pose)
    try:
        await asyncio.sleep(seconds)
    finally:
        unsubscribe()
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task


async def lab_check(
    connect_url: str,
    mocap_url: str,
    frame: FrameConvention,
    still: float,
    turn: float,
    declination: float,
    say: Callable[[str], None],
    timeout: float = 60.0,
    forward: bool = True,
) -> int:
    """Run the check; 0 when nothing needs changing, 1 when something does."""
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    from groundctl.runtime.session import vehicle_session

    async with vehicle_session(connect_url, mocap_url, "mocap", lambda _t: None, timeout,
                               frame, forward) as session:  # fmt: skip
        await TelemetryAsync(session.system).set_rate_imu(50.0)
        say(f"on the ground, still, for {still:g} s (leave it where it stands)")
        rec = Recording()
        await collect(session.system, session.source, session.link, rec, still)
        to_monotonic = session.link.boot_clock.to_monotonic
        lines, options, heading = still_report(rec, frame, declination, to_monotonic)
        for line in lines:
            say(f"  {line}")
        ev_delay = math.nan
        if turn > 0:
            say("now " + TURN_HOW.format(turn=turn))
            moving = Recording()
            await collect(session.system, session.source, session.link, moving, turn)
            forward = (session.forwarder.stats.percentile(50)
                       if session.forwarder is not None else 0.0)  # fmt: skip
            more, found, ev_delay = turn_report(moving, frame, forward, to_monotonic)
            for line in more:
                say(f"  {line}")
            body = [int(o.split()[1]) for o in found if o.startswith("--mocap-body-yaw")]
            heading += body[0] if body else 0.0  # on the ground it saw the world less the body
            options += found
            if not math.isnan(ev_delay):
                say(f"  EKF2_EV_DELAY: {ev_delay:.0f} ms (the mocap's delay and groundctl's)")
        if abs(heading) > HEADING_HINT:  # NaN: no magnetometer, nothing said
            options.insert(0, f"--mocap-yaw {round(heading):d}")
        params = await session.link.all_params()
        report = parameter_report(params, ev_delay)
        for line in report:
            say(line)
    if options:
        fixed = " ".join(dict.fromkeys(options))
        say(f"fly with: groundctl fly MISSION {fixed} ...")
    else:
        as_read = frame_option(frame.name, math.degrees(frame.yaw_offset))
        say(f"the mocap's frame: right as read ({as_read})")
    differs = any("differs" in line for line in report)
    return 1 if options or differs else 0
