"""The gates before arming (DESIGN 6.1, the flight core's PREFLIGHT): what can be checked
of a lab's set-up before the motors start, each refusal one line — the check, the values,
the fix. Pure: every input is given.

A lab's set-up is wrong more often than its controller: the mocap's up axis, its yaw, the
vehicle's origin, EKF2 not fusing the vision, PX4's own pre-arm checks. Where both exist,
the mocap pose is compared with the vehicle's own estimate — PX4's roll and pitch come
from gravity, so an axis mistake shows at once on the ground — and a mismatch is traced to
the frame option that removes it (:func:`frame_fix`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from groundctl.control.rotations import euler_from_quat
from groundctl.control.types import Vec
from groundctl.mission.schema import GuardLimits
from groundctl.mocap.source import PoseSample
from labspec.frames import WORLDS, FrameConvention

GATE_NAMES = (
    "pose", "link", "geofence", "mocap-rate", "frame", "estimate", "vision", "px4", "battery",
    "reference",
)  # fmt: skip
"""Every gate, in the order they are judged (``--skip-gate NAME``)."""
POSITION_TOLERANCE = 0.05
"""m the mocap and the vehicle's estimate may differ by before arming."""
TILT_TOLERANCE = 3.0
"""deg of roll or pitch between the mocap and the vehicle's own attitude."""
YAW_TOLERANCE = 5.0
"""deg of yaw between them."""
MIN_BATTERY = 0.3
"""Fraction of charge below which a flight does not start."""
JITTER_INTERVALS = 10
"""Pose intervals needed before the stream's jitter is judged."""
FRAME_POSITION_TOLERANCE = 0.15
"""m within which a candidate frame's position must meet the vehicle's estimate."""
FRAME_INFORMATIVE = 0.3
"""m from the origin beyond which a position's direction tells the world's yaw."""
FLOOR_TOLERANCE = 0.3
"""m from the mocap's floor plane a landed vehicle's body may be (its markers' height)."""
ORIGIN_JUMP = 10.0
"""m of height between the mocap and the estimate beyond which the vehicle's global
origin (its altitude) is the likely cause: EKF2 moves its local z with it."""


@dataclass(frozen=True)
class VehicleHealth:
    """What the vehicle says of its readiness."""

    armable: bool
    """PX4's pre-arm checks pass (SYS_STATUS's PREARM_CHECK, MAVSDK's ``is_armable``)."""
    local_position_ok: bool
    preflight_failure: str | None = None
    """PX4's newest outstanding ``Preflight Fail: …`` (STATUSTEXT), without the prefix."""
    battery: float = math.nan
    """Fraction of charge remaining (NaN: not reported)."""
    vision: bool | None = None
    """SYS_STATUS's vision position sensor healthy; None: not reported."""


@dataclass(frozen=True)
class GateSettings:
    """How a flight's gates run."""

    frame: FrameConvention | None = None
    """The mocap convention in use (the frame fix is searched from it); None: no mocap."""
    pose_is_mocap: bool = False
    """The flown pose is the mocap's (else the vehicle's own, beside a mocap witness)."""
    forwarding: bool = False
    """The mocap is forwarded to the vehicle as vision: PX4 must be fusing it."""
    skip: frozenset[str] = frozenset()
    wait: float = 0.0
    """s a failing gate may take to pass before the flight is refused (0: at once)."""
    hold: float = 0.0
    """s every gate must pass in a row before arming (an EKF2 taking up a new vision
    stream reports healthy, then not, for a moment)."""


@dataclass(frozen=True)
class GateView:
    """One look at the set-up."""

    now: float
    mocap: PoseSample | None
    """The mocap's pose (the flown one, or the witness beside a telemetry pose)."""
    pose: PoseSample | None
    """The pose the flight flies on."""
    estimate: Vec | None
    """The vehicle's own local position, NED (None: none, or it is the flown pose)."""
    attitude: Vec | None
    """The vehicle's own attitude estimate ``[w, x, y, z]``."""
    health: VehicleHealth | None
    pose_rate: float
    intervals: Sequence[float]
    """The newest pose intervals, s."""
    link_age: float
    landed: bool = False
    """The vehicle says it is on the ground: its body is on the mocap's floor."""


@dataclass(frozen=True)
class Gate:
    name: str
    state: str
    """``pass``, ``FAIL``, ``n/a`` (nothing to judge it on) or ``skipped``."""
    text: str

    @property
    def line(self) -> str:
        return f"gate {self.name}: {self.state} — {self.text}"


@dataclass(frozen=True)
class FrameFix:
    """A convention under which the mocap agrees with the vehicle's attitude."""

    name: str
    yaw_deg: float
    """The world's yaw offset that also makes the headings agree."""
    option: str
    """The command-line options that select it."""
    cause: str


@dataclass(frozen=True)
class AttitudeDifference:
    roll: float
    pitch: float
    yaw: float
    """deg, mocap minus vehicle (yaw wrapped to ±180)."""

    @property
    def level_ok(self) -> bool:
        return abs(self.roll) <= TILT_TOLERANCE and abs(self.pitch) <= TILT_TOLERANCE

    @property
    def ok(self) -> bool:
        return self.level_ok and abs(self.yaw) <= YAW_TOLERANCE


def _wrap_deg(angle: float) -> float:
    return (angle + 180.0) % 360.0 - 180.0


def attitude_difference(mocap: Vec, vehicle: Vec) -> AttitudeDifference:
    """Roll, pitch and yaw of the mocap's attitude minus the vehicle's, deg."""
    m = [math.degrees(a) for a in euler_from_quat(mocap)]
    v = [math.degrees(a) for a in euler_from_quat(vehicle)]
    return AttitudeDifference(m[0] - v[0], m[1] - v[1], _wrap_deg(m[2] - v[2]))


def frame_option(name: str, yaw_deg: float) -> str:
    """The ``groundctl`` options that select a frame convention."""
    words = [f"--mocap-frame {name}"]
    if round(yaw_deg):
        words.append(f"--mocap-yaw {round(yaw_deg):d}")
    return " ".join(words)


def _heading_of(position: Vec) -> float:
    return math.degrees(math.atan2(float(position[1]), float(position[0])))


def _position_yaw(candidate: Vec, estimate: Vec) -> float | None:
    """The world yaw (deg) that turns ``candidate`` onto ``estimate``, NaN when any does
    (both near the origin), None when none does (heights or distances differ)."""
    if abs(float(candidate[2] - estimate[2])) > FRAME_POSITION_TOLERANCE:
        return None
    ours, theirs = float(np.hypot(*candidate[:2])), float(np.hypot(*estimate[:2]))
    if abs(ours - theirs) > FRAME_POSITION_TOLERANCE:
        return None
    if min(ours, theirs) < FRAME_INFORMATIVE:
        return math.nan
    return _wrap_deg(_heading_of(estimate) - _heading_of(candidate))


def frame_fix(
    convention: FrameConvention,
    mocap: PoseSample,
    attitude: Vec | None,
    estimate: Vec | None,
    landed: bool = False,
) -> FrameFix | None:
    """The convention (of :data:`labspec.frames.WORLDS`) and world yaw under which the
    raw mocap pose behind ``mocap`` (read with ``convention``) agrees with the vehicle's
    attitude, its own position ``estimate`` (one of its own: not fused from this mocap)
    and, ``landed``, the floor: the same up axis first, then the smallest change of yaw.
    None: none does (a rigid body not aligned with the vehicle, or the position is off for
    another reason)."""
    raw_p, raw_q = convention.from_ned(mocap.position, mocap.attitude)
    in_use = math.degrees(convention.yaw_offset)
    found: list[tuple[bool, float, FrameFix]] = []
    for name in WORLDS:
        p, q = FrameConvention(name, 0.0, convention.body_alignment).to_ned(raw_p, raw_q)
        if landed and abs(float(p[2])) > FLOOR_TOLERANCE:
            continue
        yaws: list[float] = []
        if attitude is not None:
            diff = attitude_difference(q, attitude)
            if not diff.level_ok:
                continue
            yaws.append(_wrap_deg(-diff.yaw))  # Rz(ψ) on the world adds ψ to the heading
        if estimate is not None:
            by_position = _position_yaw(p, estimate)
            if by_position is None:
                continue
            if not math.isnan(by_position):
                yaws.append(by_position)
        if len(yaws) == 2 and abs(_wrap_deg(yaws[0] - yaws[1])) > 2 * YAW_TOLERANCE:
            continue
        yaw = float(round(yaws[0])) if yaws else in_use
        if name == convention.name and abs(_wrap_deg(yaw - in_use)) <= YAW_TOLERANCE:
            continue  # the one in use: it is not the frame
        if name != convention.name:
            cause = f"the mocap streams {name} axes, read as {convention.name} (its up axis)"
        else:
            cause = (
                f"the mocap's heading is {_wrap_deg(in_use - yaw):+.0f}° off the vehicle's: "
                "the mocap world's yaw, or the rigid body's (groundctl lab-check tells which)"
            )
        fix = FrameFix(name, yaw, frame_option(name, yaw), cause)
        found.append((name != convention.name, abs(_wrap_deg(yaw - in_use)), fix))
    return min(found, key=lambda item: item[:2])[2] if found else None


def _pose_gate(view: GateView, guard: GuardLimits) -> Gate:
    pose = view.pose
    if pose is None or not pose.valid:
        return Gate("pose", "FAIL", "no valid pose; fix: is the mocap streaming the rigid body "
                    "'vehicle' (tracked, in view of the cameras)?")  # fmt: skip
    age = view.now - pose.received
    if age > guard.mocap_timeout:
        return Gate("pose", "FAIL", f"newest pose {age * 1e3:.0f} ms old (limit "
                    f"{guard.mocap_timeout * 1e3:.0f}); fix: is the stream running?")  # fmt: skip
    return Gate("pose", "pass", f"valid, {age * 1e3:.0f} ms old")


def _link_gate(view: GateView, guard: GuardLimits) -> Gate:
    if view.link_age > guard.link_timeout:
        return Gate("link", "FAIL", f"no telemetry for {view.link_age:.1f} s (limit "
                    f"{guard.link_timeout:g}); fix: check the MAVLink connection")  # fmt: skip
    return Gate("link", "pass", f"telemetry {view.link_age * 1e3:.0f} ms ago")


def _geofence_gate(view: GateView, guard: GuardLimits) -> Gate:
    if view.pose is None:
        return Gate("geofence", "n/a", "no pose")
    p = [float(v) for v in view.pose.position]
    low, high = guard.geofence_min, guard.geofence_max
    shown = ", ".join(f"{v:+.2f}" for v in p)
    if not all(lo <= v <= hi for lo, v, hi in zip(low, p, high, strict=True)):
        fence = f"{list(low)}..{list(high)}"
        return Gate("geofence", "FAIL", f"pose N, E, D = {shown} m outside {fence}; fix: put "
                    "the vehicle inside the mission's [guard] geofence, or move the fence "
                    "(and check the mocap's origin)")  # fmt: skip
    altitude = -p[2]
    if not guard.min_altitude <= altitude <= guard.max_altitude:
        return Gate("geofence", "FAIL", f"altitude {altitude:.2f} m outside "
                    f"[{guard.min_altitude:g}, {guard.max_altitude:g}]; fix: the mocap's "
                    "origin (ground plane) or the mission's [guard] altitudes")  # fmt: skip
    return Gate("geofence", "pass", f"pose N, E, D = {shown} m inside")


def _rate_gate(view: GateView, guard: GuardLimits, window: tuple[float, float] | None) -> Gate:
    low, high = window or guard.mocap_rate_window
    if view.pose_rate <= 0:
        return Gate("mocap-rate", "n/a", "no rate measured yet")
    if not low <= view.pose_rate <= high:
        return Gate("mocap-rate", "FAIL", f"pose stream at {view.pose_rate:.0f} Hz outside "
                    f"[{low:g}, {high:g}]; fix: the mocap's frame rate (or the mission's "
                    "[guard] mocap_rate_window)")  # fmt: skip
    if len(view.intervals) < JITTER_INTERVALS:
        return Gate("mocap-rate", "pass", f"{view.pose_rate:.0f} Hz")
    jitter = float(np.std(view.intervals))
    period = 1.0 / view.pose_rate
    if jitter > period:
        return Gate("mocap-rate", "FAIL", f"{view.pose_rate:.0f} Hz with {jitter * 1e3:.1f} ms "
                    f"jitter (limit: the period, {period * 1e3:.1f} ms): frames arrive in bursts; "
                    "fix: the network between mocap and groundctl (wired, not Wi-Fi)")  # fmt: skip
    return Gate("mocap-rate", "pass", f"{view.pose_rate:.0f} Hz, jitter {jitter * 1e3:.1f} ms")


def _frame_gate(view: GateView, settings: GateSettings) -> tuple[Gate, FrameFix | None]:
    """The mocap's frame: does another convention explain a mismatch of attitude, of the
    position's direction with the vehicle's own estimate (one not fused from this mocap),
    or of a landed vehicle's height with the floor?"""
    mocap, attitude, frame = view.mocap, view.attitude, settings.frame
    own = None if settings.forwarding else view.estimate  # fused, it follows the mocap
    if mocap is None or frame is None or (attitude is None and own is None and not view.landed):
        return Gate("frame", "n/a", "no mocap and vehicle estimate to compare"), None
    values = "no vehicle attitude"
    if attitude is not None:
        diff = attitude_difference(mocap.attitude, attitude)
        values = (f"mocap − vehicle roll {diff.roll:+.1f}°, pitch {diff.pitch:+.1f}°, yaw "
                  f"{diff.yaw:+.1f}° (limits {TILT_TOLERANCE:g}°, {TILT_TOLERANCE:g}°, "
                  f"{YAW_TOLERANCE:g}°)")  # fmt: skip
    height = float(mocap.position[2])
    if view.landed:
        values += f"; landed, {-height:+.2f} m above the mocap's floor"
    attitude_ok = attitude is None or attitude_difference(mocap.attitude, attitude).ok
    apart = 0.0 if own is None else float(np.linalg.norm(own - mocap.position))
    floor_ok = not view.landed or abs(height) <= FLOOR_TOLERANCE
    if attitude_ok and apart <= POSITION_TOLERANCE and floor_ok:
        return Gate("frame", "pass", values), None
    fix = frame_fix(frame, mocap, attitude, own, view.landed)
    if fix is not None:
        return Gate("frame", "FAIL", f"{values}: {fix.cause}; fix: {fix.option}"), fix
    if not attitude_ok:
        text = (f"{values}: no mocap frame explains it — the rigid body is not aligned with "
                "the vehicle; fix: re-create it with the vehicle level and its nose along the "
                "mocap's forward axis (groundctl lab-check)")  # fmt: skip
        return Gate("frame", "FAIL", text), None
    if not floor_ok:
        text = (
            f"{values}: no mocap frame puts it on the floor — fix: the mocap's ground "
            "plane (set it with the calibration square on the floor)"
        )
        return Gate("frame", "FAIL", text), None
    return Gate("frame", "pass", values + "; the position is off for another reason"), None


def _estimate_gate(view: GateView, fix: FrameFix | None, settings: GateSettings) -> Gate:
    if view.mocap is None or view.estimate is None:
        return Gate("estimate", "n/a", "no mocap and vehicle position to compare")
    delta = view.estimate - view.mocap.position
    distance = float(np.linalg.norm(delta))
    shown = ", ".join(f"{v:+.2f}" for v in delta)
    values = f"vehicle − mocap N, E, D = {shown} m ({distance:.3f} m, limit {POSITION_TOLERANCE:g})"
    if distance <= POSITION_TOLERANCE:
        return Gate("estimate", "pass", values)
    if fix is not None:
        cause = f"the mocap frame ({fix.cause}); fix: {fix.option}"
    elif abs(float(delta[2])) > ORIGIN_JUMP:
        cause = ("the vehicle's global origin moved (another program sent SET_GPS_GLOBAL_ORIGIN "
                 "at a field altitude: EKF2 shifts its local z by it); fix: stop that program "
                 "(MAVROS, a second ground station) and reboot the vehicle")  # fmt: skip
    elif settings.forwarding:
        cause = ("PX4's local origin is not the mocap's: it is not fusing the forwarded "
                 "vision yet, or reset its origin; fix: groundctl lab-params --connect URL "
                 "--set, reboot, and wait for EKF2 to take up the vision")  # fmt: skip
    else:
        cause = (
            "the vehicle's own position (GPS or its own origin) is not the mocap's; "
            "fix: forward the mocap as vision (groundctl lab-params), or fly on it alone"
        )
    return Gate("estimate", "FAIL", f"{values}: {cause}")


def _vision_gate(view: GateView, settings: GateSettings) -> Gate:
    if not settings.forwarding:
        return Gate("vision", "n/a", "mocap not forwarded")
    health = view.health
    if health is None:
        return Gate("vision", "n/a", "no health reported")
    if not health.local_position_ok or health.vision is False:
        said = "no valid local position" if not health.local_position_ok else "vision unhealthy"
        return Gate("vision", "FAIL", f"PX4 reports {said} while the mocap is forwarded: EKF2 is "
                    "not fusing it; fix: groundctl lab-params --connect URL --set (EKF2_EV_CTRL, "
                    "EKF2_HGT_REF), reboot the vehicle")  # fmt: skip
    return Gate("vision", "pass", "PX4 has a local position" + (
        ", vision healthy" if health.vision else ""))  # fmt: skip


def _px4_gate(view: GateView) -> Gate:
    health = view.health
    if health is None:
        return Gate("px4", "n/a", "no health reported")
    if health.preflight_failure:
        return Gate("px4", "FAIL", f"PX4 says 'Preflight Fail: {health.preflight_failure}'; fix "
                    "it on the vehicle (QGroundControl lists its checks)")  # fmt: skip
    if not health.armable:
        return Gate("px4", "FAIL", "PX4's pre-arm checks fail (no reason heard yet); fix: see "
                    "its messages in events.log or QGroundControl")  # fmt: skip
    return Gate("px4", "pass", "pre-arm checks pass")


def _battery_gate(view: GateView) -> Gate:
    health = view.health
    if health is None or not math.isfinite(health.battery):
        return Gate("battery", "n/a", "not reported")
    if health.battery < MIN_BATTERY:
        return Gate("battery", "FAIL", f"{health.battery:.0%} left (limit {MIN_BATTERY:.0%}); "
                    "fix: charge or change the battery")  # fmt: skip
    return Gate("battery", "pass", f"{health.battery:.0%} left")


def judge(
    view: GateView,
    guard: GuardLimits,
    settings: GateSettings,
    rate_window: tuple[float, float] | None = None,
) -> list[Gate]:
    """Every gate but ``reference`` (the core judges it once the others pass), in
    :data:`GATE_NAMES` order, skipped ones marked."""
    frame, fix = _frame_gate(view, settings)
    gates = [
        _pose_gate(view, guard), _link_gate(view, guard), _geofence_gate(view, guard),
        _rate_gate(view, guard, rate_window), frame, _estimate_gate(view, fix, settings),
        _vision_gate(view, settings), _px4_gate(view), _battery_gate(view),
    ]  # fmt: skip
    return [
        Gate(g.name, "skipped", f"{g.state}: {g.text}") if g.name in settings.skip else g
        for g in gates
    ]


@dataclass
class Disagreement:
    """The mocap against the vehicle's estimate during the flight: a jump of the
    estimate is an event, a disagreement above the guard's limit a reason to stop."""

    jump: float = 0.2
    """m the disagreement may change by between two looks before it is called a jump."""
    last: Vec | None = field(default=None, repr=False)

    def look(self, mocap: PoseSample | None, estimate: Vec | None) -> tuple[float, str | None]:
        """(|estimate − mocap| m, or NaN; an event if the estimate jumped)."""
        if mocap is None or estimate is None or not mocap.valid:
            return math.nan, None
        delta = estimate - mocap.position
        event = None
        if self.last is not None and float(np.linalg.norm(delta - self.last)) > self.jump:
            change = ", ".join(f"{v:+.2f}" for v in delta - self.last)
            event = f"the vehicle's estimate jumped N, E, D = {change} m against the mocap"
        self.last = delta
        return float(np.linalg.norm(delta)), event
