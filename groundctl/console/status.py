"""What the operator console decides, as pure functions of what it was told: the
flight-status banner (QGroundControl's Ready/Not Ready/Armed/Communication Lost), the
health row's verdicts, the loop's statistics, the guarded kill gesture, parameter
validation and the live-disturbance commands. The Textual app only draws these."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import Any

from groundctl.mission.schema import Disturbance, MissionError, parse_disturbance
from groundctl.mocap.source import MocapStats

HEARTBEAT_TIMEOUT = 3.0
"""s without the autopilot's HEARTBEAT before COMM LOST (MAVSDK's and QGC's 3 s)."""

KILL_WINDOW = 1.0
"""s within which the second press of the kill key must follow the first."""

FAN_LEVELS = (0.0, 3.6, 4.5, 5.5)
"""m/s at the vehicle for the paper's fan levels 0 (off) to 3 (Table 5)."""

GUST = (4.0, 2.0)
"""A gust from the panel: m/s from the north, for s."""

PAYLOAD = (0.3, 0.3)
"""The panel's slung load: kg on a cable of m (circle-wind.toml's)."""


class Level(Enum):
    OK = "ok"
    WARN = "warn"
    BAD = "bad"
    OFF = "off"


@dataclass(frozen=True)
class Banner:
    state: str
    """NOT READY, READY, ARMED, OFFBOARD, HOLD, LANDING, FAILSAFE, YIELDED or COMM LOST."""
    detail: str
    level: Level


@dataclass(frozen=True)
class VehicleStatus:
    """What the banner is judged from (the console fills it from the link)."""

    connected: bool
    heartbeat_age: float
    armed: bool = False
    in_air: bool = False
    flight_mode: str = "UNKNOWN"
    armable: bool = False
    local_position_ok: bool = False
    failsafe: str | None = None
    """The guard's reason while it is bringing the vehicle down."""
    yielded: str | None = None
    """Who took the vehicle from groundctl's flight, while it is still armed."""
    gates: tuple[tuple[str, str], ...] = ()
    """A flight's gates before arming, (name, state), while it is judging them."""


GATE_MARKS = {"pass": "✓", "FAIL": "✗", "n/a": "–", "skipped": "skipped"}
"""How the banner shows each gate's state."""


def flight_status(
    vehicle: VehicleStatus, mocap: tuple[Level, str] | None, pose_name: str = "mocap"
) -> Banner:
    """The banner: COMM LOST, then a flight's gates while it judges them, FAILSAFE and
    YIELDED, then what the armed vehicle is doing, then READY or NOT READY with every
    reason it will not arm (``mocap`` is the pose source's verdict, ``pose_name`` what the
    operator calls that source)."""
    if not vehicle.connected:
        return Banner("NOT READY", "not connected: press c to connect", Level.WARN)
    if vehicle.heartbeat_age > HEARTBEAT_TIMEOUT:
        age = vehicle.heartbeat_age
        said = f"no heartbeat for {age:.1f} s" if math.isfinite(age) else "no heartbeat yet"
        return Banner("COMM LOST", said, Level.BAD)
    if vehicle.gates and not vehicle.armed:
        failing = [name for name, state in vehicle.gates if state == "FAIL"]
        shown = "  ".join(f"{name} {GATE_MARKS.get(state, state)}" for name, state in vehicle.gates)
        if failing:
            return Banner("GATES", f"{shown} — waiting on {', '.join(failing)}", Level.BAD)
        return Banner("GATES", f"{shown} — all passed, arming", Level.OK)
    if vehicle.armed:
        quiet = "groundctl sends nothing (k k still kills)"
        if vehicle.failsafe:  # the guard's cause first, and who took over after it
            then = f"; then {vehicle.yielded}: {quiet}" if vehicle.yielded else ""
            return Banner("FAILSAFE", vehicle.failsafe + then, Level.BAD)
        if vehicle.yielded:
            return Banner("YIELDED", f"{vehicle.yielded}: {quiet}", Level.BAD)
        if vehicle.flight_mode == "LAND":
            return Banner("LANDING", "landing", Level.WARN)
        if vehicle.flight_mode == "HOLD" and vehicle.in_air:
            return Banner("HOLD", "holding position", Level.WARN)
        if vehicle.flight_mode == "OFFBOARD":
            return Banner("OFFBOARD", "groundctl is flying", Level.OK)
        where = "in the air" if vehicle.in_air else "on the ground"
        return Banner("ARMED", f"{where}, mode {vehicle.flight_mode}", Level.WARN)
    reasons = []
    if not vehicle.armable:
        reasons.append("pre-arm checks fail")
    if not vehicle.local_position_ok:
        reasons.append("no local position (mocap fused? EKF2_EV_CTRL)")
    if mocap is not None and mocap[0] is Level.BAD:
        reasons.append(f"{pose_name} {mocap[1]}")
    if reasons:
        return Banner("NOT READY", "; ".join(reasons), Level.BAD)
    return Banner("READY", "ready to fly", Level.OK)


def mocap_health(
    stats: MocapStats | None, window: tuple[float, float], timeout: float, tracked: bool
) -> tuple[Level, str]:
    """Mocap's verdict: stale (older than ``timeout``) or untracked is BAD, a rate
    outside ``window`` is WARN."""
    if stats is None:
        return Level.OFF, "off"
    if not math.isfinite(stats.age) or stats.age > timeout:
        age = "no sample" if not math.isfinite(stats.age) else f"{stats.age * 1e3:.0f} ms old"
        return Level.BAD, f"stale ({age})"
    if not tracked:
        return Level.BAD, "body not tracked"
    low, high = window
    if not low <= stats.rate_hz <= high:
        return Level.WARN, f"rate {stats.rate_hz:.0f} Hz outside [{low:g}, {high:g}]"
    return Level.OK, "ok"


def link_health(heartbeat_age: float, uplink_loss: float) -> tuple[Level, str]:
    """MAVProxy's link line: down after the heartbeat timeout, late after 1 s, lossy
    above 5 % of our packets lost."""
    if not math.isfinite(heartbeat_age) or heartbeat_age > HEARTBEAT_TIMEOUT:
        return Level.BAD, "down"
    if heartbeat_age > 1.0:
        return Level.WARN, "late"
    if math.isfinite(uplink_loss) and uplink_loss > 0.05:
        return Level.WARN, "lossy"
    return Level.OK, "ok"


class LoopStats:
    """The control loop seen from its ticks: rate over the last second, jitter (p99 of
    how late ticks ran), overruns (ticks later than one period)."""

    def __init__(self) -> None:
        self.ticks: deque[tuple[float, float]] = deque(maxlen=4000)
        self.overruns = 0
        self.count = 0
        self.dt = math.nan

    def add(self, t: float, late: float, dt: float) -> None:
        self.ticks.append((t, late))
        self.count += 1
        self.dt = dt
        if late > dt:
            self.overruns += 1

    def rate(self) -> float:
        """Hz over the newest second of mission time."""
        if len(self.ticks) < 2:
            return 0.0
        newest = self.ticks[-1][0]
        recent = [t for t, _ in self.ticks if newest - t <= 1.0]
        span = recent[-1] - recent[0]
        return (len(recent) - 1) / span if span > 0 else 0.0

    def jitter(self) -> float:
        """s, the 99th percentile of lateness over the ticks kept."""
        if not self.ticks:
            return math.nan
        late = sorted(late for _, late in self.ticks)
        return late[min(len(late) - 1, int(0.99 * len(late)))]


class KillGesture:
    """Kill needs a second press within ``window`` s of the first: one press arms it
    (the console says "press again to kill"), a second one fires, a late one re-arms."""

    def __init__(self, window: float = KILL_WINDOW) -> None:
        self.window = window
        self.first: float | None = None

    def press(self, now: float) -> bool:
        if self.first is not None and now - self.first <= self.window:
            self.first = None
            return True
        self.first = now
        return False

    def pending(self, now: float) -> bool:
        return self.first is not None and now - self.first <= self.window


def parse_param_assignment(
    text: str,
    known: dict[str, tuple[float, bool]],
    ranges: dict[str, tuple[float, float]],
) -> tuple[str, float, bool]:
    """``NAME=VALUE`` → (name, value, is_integer), checked against the vehicle's own
    parameter list (name, type) and the known ranges; ValueError says what is wrong."""
    if "=" not in text:
        raise ValueError("write NAME=VALUE, e.g. MC_ROLLRATE_P=0.15")
    name, _, raw = (part.strip() for part in text.partition("="))
    name = name.upper()
    if name not in known:
        close = [n for n in known if n.startswith(name[:4])][:4]
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ValueError(f"{name}: the vehicle has no such parameter{hint}")
    integer = known[name][1]
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{name}: {raw!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{name}: must be finite, got {raw}")
    if integer and value != int(value):
        raise ValueError(f"{name} is an integer parameter, got {raw}")
    if name in ranges:
        lo, hi = ranges[name]
        if not lo <= value <= hi:
            raise ValueError(f"{name}: {value:g} outside [{lo:g}, {hi:g}]")
    return name, value, integer


def disturbance(fields: dict[str, Any]) -> Disturbance:
    """A live change from the sim panel, validated exactly as a mission's
    ``[[disturbance]]`` (same fields, ranges and SIM_* parameters)."""
    return parse_disturbance({"at": 0.0, **fields}, "sim panel")


def fan_level(level: int) -> Disturbance:
    """The paper's fan at ``level`` (0 off … 3), aimed at the start point."""
    if not 0 <= level < len(FAN_LEVELS):
        raise MissionError(f"sim panel: fan level must be 0..{len(FAN_LEVELS) - 1}, got {level}")
    return disturbance({"fan_aim": [0.0, 0.0], "fan": FAN_LEVELS[level]})
