"""Mission files (TOML under ``missions/``): vehicle, controller with gain overrides,
trajectory segments, guard limits, success criteria, and the disturbance schedule for
flights against the simulator (DESIGN 6–7).

A file that does not parse or validate raises :class:`MissionError` naming the file,
the line and the field, before anything is armed.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.control.registry import CONTROLLERS, make_config
from groundctl.control.types import ConfigError, G, Vec
from groundctl.mission.trajectory import Hold, Move, Periodic, Segment, Trajectory

SEGMENT_FIELDS: dict[str, dict[str, Any]] = {
    "takeoff": {"altitude": None, "speed": 0.5},
    "hover": {"duration": None},
    "goto": {"position": None, "speed": 0.5},
    "line": {"to": None, "speed": 0.5},
    "circle": {"radius": None, "speed": 0.5, "laps": 1.0, "ramp": 1.0},
    "figure8": {"size": None, "speed": 0.5, "laps": 1.0, "ramp": 1.0},
    "helix": {"radius": None, "speed": 0.5, "laps": 1.0, "climb": 0.2, "ramp": 1.0},
    "land": {"speed": 0.4},
    "trajectory": {"file": None, "frame": "", "time_scale": 1.0, "speed": 0.5},
}
"""Per segment type: its fields and defaults (None: required). A ``trajectory`` flies a
file (:mod:`groundctl.mission.trajectory_file`, path relative to the mission) in its
``frame`` (default: the format's) slowed by ``time_scale``, reached from the previous
segment's end by a move at ``speed``."""

MAX_SPEED = 5.0
"""m/s: faster than any lab flight; a mission asking for more is a typo."""


def plain(values: Any) -> str:
    """A vector as a person writes it: ``[1.25, -3, 0]`` (no numpy reprs, 3 significant
    decimals at most)."""
    return "[" + ", ".join(f"{round(float(v), 3):g}" for v in values) + "]"


class MissionError(ValueError):
    """A mission that must not be flown; the message names file, line and field."""


RETAKE_MODES = ("HOLD", "POSCTL", "ALTCTL")
"""Modes a mission may re-take control from (``[guard] retake``): a pause by a ground
station or a pilot. Never Land or Return: PX4's own failsafes use them."""


@dataclass(frozen=True)
class GuardLimits:
    geofence_min: tuple[float, float, float] = (-5.0, -5.0, -4.0)
    geofence_max: tuple[float, float, float] = (5.0, 5.0, 0.5)
    """NED box, m."""
    max_tilt_deg: float = 40.0
    max_thrust: float = 0.9
    """Normalised thrust (of T_max) a reference may need at most, before arming: the rest
    is the controller's to reject disturbances with."""
    min_altitude: float = -0.5
    max_altitude: float = 4.0
    mocap_timeout: float = 0.3
    """s without a good mocap sample before the guard holds."""
    mocap_rate_window: tuple[float, float] = (60.0, 1000.0)
    """Hz the mocap stream must keep (over the last second)."""
    telemetry_rate_window: tuple[float, float] = (15.0, 1000.0)
    """Hz, the same for ``--position-source telemetry`` (LOCAL_POSITION_NED)."""
    link_timeout: float = 1.0
    """s without any telemetry before the guard calls the link lost."""
    late_loop: float = 0.35
    """s a control tick may be late before the guard holds. Shared 2-core VMs stall
    every process at once for up to ~220 ms now and then (a bare sleep loop in a
    separate process sees the same stalls); PX4's own offboard-loss timeout is 1 s."""
    land_after_hold: float = 2.0
    """s in hold before the guard lands."""
    ground_contact: float = 0.5
    """s the vehicle may report itself on the ground inside the mission's tracking window
    (where the reference is in the air) before the guard calls it a crash: a touch is
    not one (PX4's own land detector takes longer than that to say landed)."""
    estimate_disagreement: float = 0.5
    """m the vehicle's own position estimate may differ from the mocap in flight before
    the guard holds: PX4's Hold and Land fly on that estimate."""
    retake: tuple[str, ...] = ()
    """Modes (of :data:`RETAKE_MODES`) another source may switch the vehicle to without
    ending groundctl's authority: groundctl asks for OFFBOARD again and flies on. Off by
    default: any mode change groundctl did not ask for hands the vehicle over."""


@dataclass(frozen=True)
class Disturbance:
    """A change of the simulated world at mission time ``at`` (s after offboard start),
    as the simulator's SIM_* parameter values that make it."""

    at: float
    params: tuple[tuple[str, float], ...]
    summary: str


DISTURBANCE_FIELDS = {
    "at", "wind", "turbulence", "fan", "fan_aim", "payload_mass", "payload_length", "motor",
    "efficiency",
}  # fmt: skip


@dataclass(frozen=True)
class Mission:
    name: str
    description: str
    source: str
    vehicle: str
    """The simulated airframe (sim-bridge preset or file), and by default what groundctl
    is told of the vehicle."""
    controller: str
    controller_configs: dict[str, Any]
    """Config per controller that the file tunes (``[controller.gains]`` for its own,
    ``[gains.NAME]`` for the others); see :meth:`config_for`."""
    rate_hz: float | None
    segments: list[dict[str, Any]]
    guard: GuardLimits
    success: dict[str, float]
    disturbances: list[Disturbance] = field(default_factory=list)
    bench: dict[str, Any] = field(default_factory=dict)
    """The raw ``[scenario]`` and ``[paper]`` tables, for ``groundctl bench``."""
    text: str = ""
    vehicle_model: str | None = None
    """A vehicle file (``groundctl.mission.vehicle_model``): hover thrust and attitude
    loop, identified; path resolved against the mission's folder."""

    def config_for(self, name: str) -> Any:
        """The config ``name`` flies this mission with: the file's, or the published."""
        return self.controller_configs.get(name) or make_config(name)

    def tracking_window(self) -> tuple[float, float]:
        """Mission time (s) over which tracking is scored: after the leading takeoff
        segments, before the trailing land segments."""
        durations = self.trajectory().segments
        kinds = [seg["type"] for seg in self.segments]
        first = 0
        while first < len(kinds) - 1 and kinds[first] == "takeoff":
            first += 1
        last = len(kinds)
        while last > first + 1 and kinds[last - 1] == "land":
            last -= 1
        start = sum(s.duration for s in durations[:first])
        return start, start + sum(s.duration for s in durations[first:last])

    def check_reference(self, start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Refuse (MissionError) a reference that, from ``start``, leaves the guard's
        geofence or altitude limits: the guard would stop the flight there anyway."""
        trajectory = self.trajectory(start)
        lo, hi = np.array(self.guard.geofence_min), np.array(self.guard.geofence_max)
        for t in np.arange(0.0, trajectory.duration, 0.05):
            p = trajectory.at(float(t)).position
            altitude = -float(p[2])
            if np.any(p < lo) or np.any(p > hi) or altitude > self.guard.max_altitude:
                raise MissionError(
                    f"{self.source}: the reference leaves the guard's limits at t = {t:.1f} s "
                    f"(position {plain(p)} from start {plain(start)}; geofence "
                    f"{plain(lo)}..{plain(hi)}, max altitude {self.guard.max_altitude:g} m)"
                )

    def trajectory(self, start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Trajectory:
        """The reference, starting on the ground at ``start`` (NED)."""
        point = np.array(start, dtype=np.float64)
        built: list[Segment] = []
        for seg in self.segments:
            built.append(build_segment(seg, point))
            last = built[-1]
            point = last.at(last.duration).position.copy()
        return Trajectory(built)


def build_segment(seg: dict[str, Any], point: Vec) -> Segment:
    """A checked segment (:func:`check_segment`) as a piece of the reference, starting at
    ``point`` (NED)."""
    kind = seg["type"]
    if kind == "takeoff":
        end = np.array([point[0], point[1], -seg["altitude"]])
        return Move.at_speed(point, end, seg["speed"])
    if kind == "hover":
        return Hold(point.copy(), seg["duration"])
    if kind in ("goto", "line"):
        end = np.array(seg["position" if kind == "goto" else "to"], dtype=np.float64)
        return Move.at_speed(point, end, seg["speed"])
    if kind == "land":
        end = np.array([point[0], point[1], 0.0])
        return Move.at_speed(point, end, seg["speed"])
    if kind == "trajectory":
        curve = seg["curve"]
        yaw = curve.at(0.0).yaw
        transfer = Move.at_speed(point, curve.start_position, seg["speed"], yaw)
        return Trajectory([transfer, curve])
    size = float(seg["radius"] if "radius" in seg else seg["size"])
    shape = "figure8" if kind == "figure8" else "circle"
    climb = -seg.get("climb", 0.0) if kind == "helix" else 0.0
    rate = seg["speed"] / size
    return Periodic(shape, point.copy(), size, rate, seg["laps"], seg["ramp"], climb)


def _line_of(text: str, key: str, table: str | None = None, index: int = 0) -> int:
    """Best effort: the line (1-based) where ``key`` is set, inside the ``index``-th
    ``[[table]]`` / ``[table]`` when given."""
    lines = text.splitlines()
    start = 0
    if table is not None:
        header = re.compile(rf"^\s*\[\[?\s*{re.escape(table)}\s*\]\]?\s*$")
        seen = -1
        for i, line in enumerate(lines):
            if header.match(line):
                seen += 1
                if seen == index:
                    start = i
                    break
        else:
            return 0
        if not key:
            return start + 1
    pattern = re.compile(rf"^\s*{re.escape(key)}\s*=")
    for i in range(start, len(lines)):
        if i > start and table is not None and lines[i].lstrip().startswith("["):
            break
        if pattern.match(lines[i]):
            return i + 1
    return start + 1 if table is not None else 0


class FieldReader:
    """Typed field access whose errors name the file, line and field."""

    def __init__(self, text: str, source: str) -> None:
        self.text = text
        self.source = source

    def fail(
        self, message: str, key: str = "", table: str | None = None, index: int = 0
    ) -> MissionError:
        line = _line_of(self.text, key, table, index) if (key or table) else 0
        where = f"{self.source}:{line}" if line else self.source
        name = f"{table}.{key}" if table and key else (key or table or "")
        return MissionError(f"{where}: {name + ': ' if name else ''}{message}")

    def number(
        self,
        table: str | None,
        data: dict[str, Any],
        key: str,
        index: int = 0,
        positive: bool = True,
    ) -> float:
        value = data[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise self.fail(f"must be a number, got {value!r}", key, table, index)
        if positive and value <= 0:
            raise self.fail(f"must be > 0, got {value!r}", key, table, index)
        return float(value)

    def vector(
        self, table: str | None, data: dict[str, Any], key: str, length: int, index: int = 0
    ) -> list[float]:
        value = data[key]
        if not (isinstance(value, list) and len(value) == length):
            raise self.fail(f"must be {length} numbers, got {value!r}", key, table, index)
        if not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        ):
            raise self.fail(f"must be finite numbers, got {value!r}", key, table, index)
        return [float(v) for v in value]

    def only(self, table: str, data: dict[str, Any], known: set[str], index: int = 0) -> None:
        for key in data:
            if key not in known:
                raise self.fail(
                    f"unknown field (known: {', '.join(sorted(known))})", key, table, index
                )


TOP_LEVEL = {
    "mission", "vehicle", "controller", "gains", "segment", "guard", "success", "disturbance",
    "scenario", "paper",
}  # fmt: skip
"""``scenario`` and ``paper`` belong to ``groundctl bench`` (``groundctl.bench.scenarios``
validates them); a flight ignores them."""


def _disturbance(reader: FieldReader, item: dict[str, Any], i: int) -> Disturbance:
    """One ``[[disturbance]]``: ``wind = [n, e, d]`` m/s (constant, replaces the last),
    ``turbulence`` (Dryden wind at 20 ft, m/s), ``fan`` (m/s where it is aimed, 0 off;
    it blows along +x from 1 m away, aimed by ``fan_aim = [n, e]`` m from the start),
    ``payload_mass`` kg (slung, 0 releases) with ``payload_length`` m, ``motor`` (1–4)
    with ``efficiency`` (0–1)."""
    table = "disturbance"
    reader.only(table, item, DISTURBANCE_FIELDS, i)
    if "at" not in item:
        raise reader.fail("needs 'at' (s after offboard start)", "", table, i)
    at = reader.number(table, item, "at", i, positive=False)
    if at < 0:
        raise reader.fail(f"must be >= 0 s, got {at:g}", "at", table, i)
    params: list[tuple[str, float]] = []
    said: list[str] = []

    def bounded(key: str, lo: float, hi: float) -> float:
        value = reader.number(table, item, key, i, positive=False)
        if not lo <= value <= hi:
            raise reader.fail(f"must be in [{lo:g}, {hi:g}], got {value:g}", key, table, i)
        return value

    if "wind" in item:
        wind = reader.vector(table, item, "wind", 3, i)
        for axis, value in zip("NED", wind, strict=True):
            if abs(value) > (20.0 if axis != "D" else 5.0):
                raise reader.fail(f"wind {axis} {value:g} m/s is out of range", "wind", table, i)
            params.append((f"SIM_WIND_{axis}", value))
        said.append(f"wind {wind} m/s")
    if "turbulence" in item:
        params.append(("SIM_TURB_W20", bounded("turbulence", 0.0, 30.0)))
        said.append(f"turbulence {item['turbulence']:g} m/s")
    if "fan_aim" in item:  # before the speed: the fan starts where it is aimed
        aim = reader.vector(table, item, "fan_aim", 2, i)
        if max(abs(a) for a in aim) > 50.0:
            raise reader.fail(f"must be within 50 m of the start, got {aim}", "fan_aim", table, i)
        params += [("SIM_FAN_N", aim[0]), ("SIM_FAN_E", aim[1])]
        said.append(f"fan aimed {aim} m from the start")
    if "fan" in item:
        params.append(("SIM_FAN_SPD", bounded("fan", 0.0, 15.0)))
        said.append(f"fan {item['fan']:g} m/s" if item["fan"] else "fan off")
    if "payload_length" in item:
        params.append(("SIM_PLD_LEN", bounded("payload_length", 0.01, 2.0)))
    if "payload_mass" in item:
        mass = bounded("payload_mass", 0.0, 2.0)
        params.append(("SIM_PLD_MASS", mass))
        said.append(f"payload {mass:g} kg" if mass else "payload released")
    if ("motor" in item) != ("efficiency" in item):
        raise reader.fail("motor and efficiency go together", "motor", table, i)
    if "motor" in item:
        motor = bounded("motor", 1, 4)
        if motor != int(motor):
            raise reader.fail(f"must be 1, 2, 3 or 4, got {motor:g}", "motor", table, i)
        efficiency = bounded("efficiency", 0.0, 1.0)
        params.append((f"SIM_MOT{int(motor)}_EFF", efficiency))
        said.append(f"motor {int(motor)} at {efficiency:.0%}")
    if not params:
        raise reader.fail("changes nothing (give wind, turbulence, fan, payload_mass or motor)",
                          "at", table, i)  # fmt: skip
    return Disturbance(at, tuple(params), ", ".join(said))


def check_segment(
    reader: FieldReader, seg: dict[str, Any], i: int, guard: GuardLimits
) -> dict[str, Any]:
    """The ``i``-th ``[[segment]]`` checked (fields, speed, the tilt a periodic path
    needs under ``guard``), its defaults filled in; a trajectory's file read."""
    max_accel = G * math.tan(math.radians(guard.max_tilt_deg)) * 0.7
    kind = seg.get("type")
    if kind not in SEGMENT_FIELDS:
        raise reader.fail(
            f"unknown segment type {kind!r} (known: {', '.join(SEGMENT_FIELDS)})",
            "type",
            "segment",
            i,
        )
    spec = SEGMENT_FIELDS[kind]
    reader.only("segment", seg, {"type", *spec}, i)
    out: dict[str, Any] = {"type": kind}
    for key, default in spec.items():
        if key not in seg:
            if default is None:
                raise reader.fail(f"{kind} needs {key!r}", "type", "segment", i)
            out[key] = default
        elif key in ("position", "to"):
            out[key] = reader.vector("segment", seg, key, 3, i)
        elif key in ("file", "frame"):
            if not isinstance(seg[key], str):
                raise reader.fail(f"must be a string, got {seg[key]!r}", key, "segment", i)
            out[key] = seg[key]
        else:
            out[key] = reader.number("segment", seg, key, i, positive=key != "climb")
    if out.get("speed", 0.0) > MAX_SPEED:
        raise reader.fail(
            f"infeasible speed {out['speed']:g} m/s (at most {MAX_SPEED:g})",
            "speed",
            "segment",
            i,
        )
    if kind == "trajectory":
        out["curve"] = _trajectory_file(reader, out, i)
    size = out.get("radius", out.get("size"))
    if size is not None:
        accel = out["speed"] ** 2 / size * (1.0 if kind != "figure8" else math.sqrt(5.0))
        if accel > max_accel:
            raise reader.fail(
                f"infeasible speed {out['speed']:g} m/s: needs {accel:.1f} m/s² on this path, "
                f"the {guard.max_tilt_deg:g}° tilt limit allows {max_accel:.1f}",
                "speed", "segment", i,
            )  # fmt: skip
    return out


def _trajectory_file(reader: FieldReader, seg: dict[str, Any], i: int) -> Any:
    """The segment's file, read and checked (its own errors name its line and column)."""
    from groundctl.mission.trajectory_file import FRAMES, load_trajectory

    if seg["frame"] and seg["frame"] not in FRAMES:
        raise reader.fail(f"must be one of {', '.join(FRAMES)}, got {seg['frame']!r}", "frame",
                          "segment", i)  # fmt: skip
    path = Path(seg["file"])
    if not path.is_absolute():
        path = Path(reader.source).parent / path
    seg["file"] = os.path.normpath(path)
    return load_trajectory(seg["file"], seg["frame"] or None, seg["time_scale"])


def parse_disturbance(item: dict[str, Any], source: str) -> Disturbance:
    """One disturbance given as a table's fields (the console's live panel), checked
    as a mission's ``[[disturbance]]`` is."""
    return _disturbance(FieldReader("", source), item, 0)


def read_tables(text: str, source: str, known: set[str]) -> tuple[FieldReader, dict[str, Any]]:
    """A TOML file's text parsed, refusing a top-level table not in ``known`` (by name
    and line), with the reader its fields are then checked with."""
    reader = FieldReader(text, source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise MissionError(f"{source}: not valid TOML: {err}") from None
    for key in data:
        if key not in known:
            raise reader.fail(f"unknown table (known: {', '.join(sorted(known))})", key)
    return reader, data


def parse_mission(text: str, source: str = "<mission>") -> Mission:
    """Validate a mission file's text; raises :class:`MissionError`."""
    reader, data = read_tables(text, source, TOP_LEVEL)
    meta = data.get("mission", {})
    reader.only("mission", meta, {"name", "description"})
    vehicle = data.get("vehicle", {})
    reader.only("vehicle", vehicle, {"preset", "file", "model"})
    vehicle_name = str(vehicle.get("file", vehicle.get("preset", "standard")))
    vehicle_model = None
    if "model" in vehicle:
        if not isinstance(vehicle["model"], str):
            raise reader.fail("must be a vehicle file's path", "model", "vehicle")
        vehicle_model = os.path.normpath(Path(source).parent / vehicle["model"])

    ctrl = data.get("controller", {})
    reader.only("controller", ctrl, {"name", "rate_hz", "gains"})
    name = ctrl.get("name", "cfo-mcpcc")
    if name not in CONTROLLERS:
        raise reader.fail(
            f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})", "name", "controller"
        )
    tables = {"controller.gains": (name, dict(ctrl.get("gains", {})))}
    for other, gains in data.get("gains", {}).items():
        if other not in CONTROLLERS:
            raise reader.fail(
                f"unknown controller {other!r} (known: {', '.join(CONTROLLERS)})", "", "gains"
            )
        if other == name and "gains" in ctrl:
            raise reader.fail(f"{name} is tuned twice: here and in [controller.gains]", "",
                              f"gains.{other}")  # fmt: skip
        tables[f"gains.{other}"] = (other, dict(gains))
    configs: dict[str, Any] = {}
    for table, (controller_name, gains) in tables.items():
        why = gains.pop("why", "")
        if not isinstance(why, str):
            raise reader.fail("must be a string saying why these gains", "why", table)
        try:
            configs[controller_name] = make_config(controller_name, gains)
        except ConfigError as err:
            raise reader.fail(str(err), "", table) from None
    rate = reader.number("controller", ctrl, "rate_hz") if "rate_hz" in ctrl else None

    segments = data.get("segment", [])
    if not isinstance(segments, list) or not segments:
        raise reader.fail("a mission needs at least one [[segment]]", "segment")
    guard_data = data.get("guard", {})
    guard_fields = set(GuardLimits.__dataclass_fields__)
    reader.only("guard", guard_data, guard_fields)
    guard_values: dict[str, Any] = {}
    for key, value in guard_data.items():
        if key == "retake":
            if not (isinstance(value, list) and all(v in RETAKE_MODES for v in value)):
                raise reader.fail(
                    f"must be a list of modes from {', '.join(RETAKE_MODES)}", key, "guard"
                )
            guard_values[key] = tuple(value)
        elif isinstance(value, list):
            guard_values[key] = tuple(reader.vector("guard", guard_data, key, len(value)))
        else:
            guard_values[key] = reader.number("guard", guard_data, key, positive=False)
    guard = GuardLimits(**guard_values)
    checked = [check_segment(reader, seg, i, guard) for i, seg in enumerate(segments)]

    success = data.get("success", {})
    reader.only("success", success, {"max_rmse_m", "max_error_m"})
    success_values = {k: reader.number("success", success, k) for k in success}
    disturbances = [
        _disturbance(reader, item, i) for i, item in enumerate(data.get("disturbance", []))
    ]
    disturbances.sort(key=lambda d: d.at)
    return Mission(
        name=str(meta.get("name", Path(source).stem)),
        description=str(meta.get("description", "")),
        source=source,
        vehicle=vehicle_name,
        vehicle_model=vehicle_model,
        controller=name,
        controller_configs=configs,
        rate_hz=rate,
        segments=checked,
        guard=guard,
        success=success_values,
        disturbances=list(disturbances),
        bench={key: data[key] for key in ("scenario", "paper") if key in data},
        text=text,
    )


def load_mission(path: str | Path) -> Mission:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise MissionError(f"{p}: cannot read: {err.strerror}") from None
    return parse_mission(text, str(p))
