"""Trajectories made elsewhere, read from a file: sampled CSV or uav_trajectories'
piecewise polynomials (the format Crazyswarm flies).

Sampled CSV — a header, then one row per sample::

    t,north,east,down[,yaw][,v_north,v_east,v_down][,a_north,a_east,a_down]

``t`` in s from the segment's start (strictly increasing, any spacing), positions in m in
the mission frame (``frame = "ned"``; ``"enu"`` reads the columns ``t,x,y,z`` — east,
north, up), ``yaw`` in rad. Between samples the reference is C²: with velocity and
acceleration given, a quintic Hermite through all three; without them, a cubic spline
(not-a-knot) through the positions and its derivatives; a missing one of the two is
taken from that spline.

Polynomials — one row per piece, 33 columns::

    Duration,x^0,…,x^7,y^0,…,y^7,z^0,…,z^7,yaw^0,…,yaw^7

each piece's time running from 0 to its duration, in Crazyswarm's world frame (``enu``:
x east, y north, z up, yaw counter-clockwise from x) unless ``frame = "ned"``; evaluated
exactly, with their derivatives.

Every error names the file, the line and the column (``file:line:column: …``).
"""

from __future__ import annotations

import bisect
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from groundctl.control.types import Reference, Vec
from groundctl.mission.schema import GuardLimits, Mission, MissionError, parse_mission
from groundctl.mission.writer import dumps

FRAMES = ("ned", "enu")
POLY_DEGREE = 7
POLY_COLUMNS = 1 + 4 * (POLY_DEGREE + 1)
SAMPLED_AXES = {
    "ned": ("north", "east", "down"),
    "enu": ("x", "y", "z"),
}
"""The position columns a sampled file has in each frame."""


def enu_to_ned(vectors: Vec) -> Vec:
    """x east, y north, z up → north, east, down (last axis)."""
    out = np.empty_like(vectors)
    out[..., 0], out[..., 1], out[..., 2] = vectors[..., 1], vectors[..., 0], -vectors[..., 2]
    return out


class TrajectoryFileError(MissionError):
    """A trajectory file that must not be flown; the message is ``file:line:column: …``."""


@dataclass(frozen=True)
class _Cells:
    """One CSV line split into fields, with the column (1-based) each starts at."""

    line: int
    fields: list[str]
    columns: list[int]


def _rows(text: str) -> list[_Cells]:
    """Non-blank lines that are not ``#`` comments, split on commas."""
    out = []
    for number, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        fields, columns, start = [], [], 0
        for part in raw.split(","):
            columns.append(start + 1 + (len(part) - len(part.lstrip())))
            fields.append(part.strip())
            start += len(part) + 1
        out.append(_Cells(number, fields, columns))
    return out


def _number(source: str, cells: _Cells, index: int, name: str) -> float:
    where = f"{source}:{cells.line}:{cells.columns[index]}"
    try:
        value = float(cells.fields[index])
    except ValueError:
        raise TrajectoryFileError(
            f"{where}: {name}: not a number: {cells.fields[index]!r}"
        ) from None
    if not math.isfinite(value):
        raise TrajectoryFileError(f"{where}: {name}: must be finite, got {cells.fields[index]}")
    return value


def _table(source: str, rows: list[_Cells], names: list[str]) -> Vec:
    """The data rows as numbers, each of ``len(names)`` fields."""
    out = np.empty((len(rows), len(names)))
    for i, cells in enumerate(rows):
        if len(cells.fields) != len(names):  # the first extra field, or past the last
            many = len(cells.fields) > len(names)
            column = (cells.columns[len(names)] if many
                      else cells.columns[-1] + len(cells.fields[-1]))  # fmt: skip
            raise TrajectoryFileError(
                f"{source}:{cells.line}:{column}: {len(cells.fields)} columns, the header has "
                f"{len(names)} ({','.join(names)})"
            )
        out[i] = [_number(source, cells, j, name) for j, name in enumerate(names)]
    return out


class _Timed:
    """Time scaling shared by both formats: ``time_scale`` 2 flies the file in twice its
    time (Crazyswarm's ``timescale``), at half the speed and a quarter the acceleration."""

    duration: float
    time_scale: float
    source: str
    derivatives: str
    """How velocity and acceleration are had: from the file, or differentiated."""

    def _local(self, t: float) -> Reference:
        raise NotImplementedError

    def at(self, t: float) -> Reference:
        k = self.time_scale
        local = self._local(min(max(t, 0.0), self.duration) / k)
        return Reference(local.position, local.velocity / k, local.acceleration / k**2, local.yaw)

    def describe(self) -> str:
        raise NotImplementedError

    def samples(self, rate_hz: float = 100.0) -> tuple[Vec, Vec, Vec, Vec]:
        """Time, position, velocity, acceleration at ``rate_hz`` over the whole file."""
        t = np.linspace(0.0, self.duration, max(2, round(self.duration * rate_hz) + 1))
        refs = [self.at(float(x)) for x in t]
        return (
            t,
            np.array([r.position for r in refs]),
            np.array([r.velocity for r in refs]),
            np.array([r.acceleration for r in refs]),
        )


class SampledTrajectory(_Timed):
    """A sampled CSV, C² between its samples (see the module docstring)."""

    def __init__(
        self,
        t: Vec,
        position: Vec,
        velocity: Vec | None = None,
        acceleration: Vec | None = None,
        yaw: Vec | None = None,
        time_scale: float = 1.0,
        source: str = "<samples>",
    ) -> None:
        t = np.asarray(t, dtype=np.float64)
        position = np.asarray(position, dtype=np.float64)
        if len(t) < 2 or not np.all(np.diff(t) > 0) or position.shape != (len(t), 3):
            raise TrajectoryFileError(f"{source}: needs >= 2 samples at increasing times")
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise TrajectoryFileError(f"{source}: time_scale must be > 0, got {time_scale!r}")
        self.t, self.source, self.time_scale = t - t[0], source, time_scale
        self.duration = float(self.t[-1]) * time_scale
        spline = (
            CubicSpline(self.t, position)
            if len(t) > 2
            else CubicSpline(self.t, position, bc_type="natural")
        )
        self._spline: CubicSpline | None = None
        given = [name for name, v in (("velocity", velocity), ("acceleration", acceleration))
                 if v is not None]  # fmt: skip
        if not given:
            self._spline = spline
            self.derivatives = "velocity and acceleration differentiated from a cubic spline"
        else:
            v = spline(self.t, 1) if velocity is None else np.asarray(velocity, dtype=np.float64)
            a = (
                spline(self.t, 2)
                if acceleration is None
                else np.asarray(acceleration, dtype=np.float64)
            )
            self._coefficients = quintic_hermite(self.t, position, v, a)
            taken = " and ".join(given)
            self.derivatives = f"{taken} from the file" + (
                "" if len(given) == 2 else ", the other differentiated from a cubic spline"
            )
        self._yaw = None if yaw is None else CubicSpline(self.t, np.unwrap(yaw))
        self.start_position = np.asarray(position[0], dtype=np.float64)

    def describe(self) -> str:
        scale = f", time scale {self.time_scale:g}" if self.time_scale != 1.0 else ""
        return (f"{self.source}: {len(self.t)} samples over {self.duration:.1f} s{scale}; "
                f"{self.derivatives}")  # fmt: skip

    def _local(self, t: float) -> Reference:
        yaw = 0.0 if self._yaw is None else float(self._yaw(t))
        if self._spline is not None:
            s = self._spline
            return Reference(s(t), s(t, 1), s(t, 2), yaw)
        i = min(max(bisect.bisect_right(self.t.tolist(), t) - 1, 0), len(self.t) - 2)
        p, v, a = _polynomial(self._coefficients[i], t - self.t[i])
        return Reference(p, v, a, yaw)


def quintic_hermite(t: Vec, p: Vec, v: Vec, a: Vec) -> Vec:
    """Per interval, the quintic's coefficients (ascending powers of the time since its
    start, ``(n − 1) × 6 × 3``) matching position, velocity and acceleration at both ends."""
    h = np.diff(t)[:, None]
    p0, p1, v0, v1, a0, a1 = p[:-1], p[1:], v[:-1], v[1:], a[:-1], a[1:]
    # what the cubic-and-up part must add at the far end, to value, rate and acceleration
    rest_p = p1 - p0 - v0 * h - a0 / 2 * h**2
    rest_v = v1 - v0 - a0 * h
    rest_a = a1 - a0
    c3 = (10 * rest_p - 4 * rest_v * h + rest_a * h**2 / 2) / h**3
    c4 = (-15 * rest_p + 7 * rest_v * h - rest_a * h**2) / h**4
    c5 = (6 * rest_p - 3 * rest_v * h + rest_a * h**2 / 2) / h**5
    return np.stack([p0, v0, a0 / 2, c3, c4, c5], axis=1)


def _polynomial(coefficients: Vec, tau: float) -> tuple[Vec, Vec, Vec]:
    """Value, first and second derivative at ``tau`` of polynomials whose ascending
    coefficients are the rows of ``coefficients`` (degree + 1 × axes)."""
    n = coefficients.shape[0]
    powers = tau ** np.arange(n)
    k = np.arange(n)
    value = powers @ coefficients
    first = (k[1:] * powers[:-1]) @ coefficients[1:]
    second = (k[2:] * (k[2:] - 1) * powers[:-2]) @ coefficients[2:]
    return value, first, second


class PolynomialTrajectory(_Timed):
    """uav_trajectories' piecewise polynomials (see the module docstring), NED."""

    def __init__(
        self,
        durations: Vec,
        coefficients: Vec,
        frame: str = "enu",
        time_scale: float = 1.0,
        source: str = "<polynomials>",
    ) -> None:
        """``coefficients``: pieces × 4 (x, y, z, yaw) × 8, ascending powers."""
        durations = np.asarray(durations, dtype=np.float64)
        coefficients = np.asarray(coefficients, dtype=np.float64)
        if frame not in FRAMES:
            raise TrajectoryFileError(f"{source}: frame must be one of {FRAMES}, got {frame!r}")
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise TrajectoryFileError(f"{source}: time_scale must be > 0, got {time_scale!r}")
        self.source, self.frame, self.time_scale = source, frame, time_scale
        self.derivatives = "velocity and acceleration exact, from the polynomials"
        # pieces × degree+1 × (3 axes + yaw), in NED
        columns = np.transpose(coefficients, (0, 2, 1)).copy()
        if frame == "enu":
            columns[:, :, :3] = enu_to_ned(columns[:, :, :3])
            columns[:, :, 3] = -columns[:, :, 3]
            columns[:, 0, 3] += math.pi / 2
        self._pieces = columns
        self._starts = np.concatenate([[0.0], np.cumsum(durations)])
        self._start_list = self._starts.tolist()
        self.duration = float(self._starts[-1]) * time_scale
        self.start_position = columns[0, 0, :3].copy()

    def describe(self) -> str:
        scale = f", time scale {self.time_scale:g}" if self.time_scale != 1.0 else ""
        pieces = f"{len(self._pieces)} polynomial pieces over {self.duration:.1f} s"
        return f"{self.source}: {pieces} in frame {self.frame}{scale}; {self.derivatives}"

    def _local(self, t: float) -> Reference:
        i = min(max(bisect.bisect_right(self._start_list, t) - 1, 0), len(self._pieces) - 1)
        p, v, a = _polynomial(self._pieces[i], t - self._starts[i])
        return Reference(p[:3], v[:3], a[:3], float(p[3]))


FileTrajectory = SampledTrajectory | PolynomialTrajectory


def parse_trajectory(
    text: str, source: str, frame: str | None = None, time_scale: float = 1.0
) -> FileTrajectory:
    """A trajectory file's text, either format (told apart by its header: ``t,…`` is
    sampled, ``Duration,…`` or no header polynomial); ``frame`` defaults to the format's
    (sampled ``ned``, polynomials ``enu``)."""
    rows = _rows(text)
    if not rows:
        raise TrajectoryFileError(f"{source}:1:1: empty: no header and no rows")
    head = rows[0]
    first = head.fields[0].lower()
    if first == "t":
        return _sampled(source, rows, frame or "ned", time_scale)
    if first == "duration" or _is_number(first):
        return _polynomials(source, rows, frame or "enu", time_scale)
    raise TrajectoryFileError(
        f"{source}:{head.line}:{head.columns[0]}: unknown header {head.fields[0]!r}: a sampled "
        "file starts 't,north,east,down', a polynomial one 'Duration,x^0,…'"
    )


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _sampled(source: str, rows: list[_Cells], frame: str, time_scale: float) -> SampledTrajectory:
    if frame not in FRAMES:
        raise TrajectoryFileError(f"{source}: frame must be one of {FRAMES}, got {frame!r}")
    head = rows[0]
    names = [name.lower() for name in head.fields]
    axes = SAMPLED_AXES[frame]
    velocity = [f"v_{a}" for a in axes]
    acceleration = [f"a_{a}" for a in axes]
    known = {"t", *axes, "yaw", *velocity, *acceleration}
    for i, name in enumerate(names):
        if name not in known:
            raise TrajectoryFileError(
                f"{source}:{head.line}:{head.columns[i]}: unknown column {head.fields[i]!r} "
                f"(known in frame {frame}: {', '.join(sorted(known))})"
            )
        if names.index(name) != i:
            raise TrajectoryFileError(
                f"{source}:{head.line}:{head.columns[i]}: column {name!r} given twice"
            )
    for required in ("t", *axes):
        if required not in names:
            end = head.columns[-1] + len(head.fields[-1])
            raise TrajectoryFileError(
                f"{source}:{head.line}:{end}: missing column {required!r} (a sampled file in "
                f"frame {frame} needs {','.join(('t', *axes))})"
            )
    for group in (velocity, acceleration):
        present = [g for g in group if g in names]
        if present and len(present) != 3:
            missing = next(g for g in group if g not in names)
            end = head.columns[-1] + len(head.fields[-1])
            raise TrajectoryFileError(
                f"{source}:{head.line}:{end}: missing column {missing!r} ({', '.join(present)} "
                "given: all three axes or none)"
            )
    data = _table(source, rows[1:], names)
    if len(data) < 2:
        raise TrajectoryFileError(f"{source}:{head.line}:1: needs at least 2 samples")
    t = data[:, names.index("t")]
    for i in range(1, len(t)):
        if not t[i] > t[i - 1]:
            cells = rows[1 + i]
            raise TrajectoryFileError(
                f"{source}:{cells.line}:{cells.columns[names.index('t')]}: t: {t[i]:g} s is not "
                f"after the previous sample's {t[i - 1]:g} s (t must increase)"
            )

    def columns(group: list[str] | tuple[str, ...]) -> Vec | None:
        if group[0] not in names:
            return None
        values = data[:, [names.index(g) for g in group]]
        return enu_to_ned(values) if frame == "enu" else values

    position = columns(axes)
    assert position is not None
    yaw = data[:, names.index("yaw")] if "yaw" in names else None
    if yaw is not None and frame == "enu":
        yaw = math.pi / 2 - yaw
    return SampledTrajectory(
        t, position, columns(velocity), columns(acceleration), yaw, time_scale, source
    )


def _polynomials(
    source: str, rows: list[_Cells], frame: str, time_scale: float
) -> PolynomialTrajectory:
    expected = ["duration"] + [f"{axis}^{k}" for axis in ("x", "y", "z", "yaw")
                               for k in range(POLY_DEGREE + 1)]  # fmt: skip
    head = rows[0]
    if not _is_number(head.fields[0]):
        names = [name.lower() for name in head.fields]
        if names != expected:
            i = next((i for i, (a, b) in enumerate(zip(names, expected, strict=False)) if a != b),
                     min(len(names), len(expected)))  # fmt: skip
            column = (head.columns[i] if i < len(names)
                      else head.columns[-1] + len(head.fields[-1]))  # fmt: skip
            raise TrajectoryFileError(
                f"{source}:{head.line}:{column}: header has {len(names)} columns, "
                f"uav_trajectories writes {POLY_COLUMNS}: Duration,x^0,…,x^7,y^0,…,yaw^7"
                + (f" (column {i + 1} is {head.fields[i]!r})" if i < len(names) else "")
            )
        rows = rows[1:]
    if not rows:
        raise TrajectoryFileError(f"{source}:{head.line}:1: no pieces")
    data = _table(source, rows, expected)
    for cells, duration in zip(rows, data[:, 0], strict=True):
        if not duration > 0:
            raise TrajectoryFileError(
                f"{source}:{cells.line}:{cells.columns[0]}: Duration: a piece must last > 0 s, "
                f"got {duration:g}"
            )
    coefficients = data[:, 1:].reshape(len(rows), 4, POLY_DEGREE + 1)
    return PolynomialTrajectory(data[:, 0], coefficients, frame, time_scale, source)


def load_trajectory(
    path: str | Path, frame: str | None = None, time_scale: float = 1.0
) -> FileTrajectory:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise TrajectoryFileError(f"{p}: cannot read trajectory: {err}") from None
    return parse_trajectory(text, str(p), frame, time_scale)


def polynomial_csv(durations: Vec, coefficients: Vec) -> str:
    """uav_trajectories' format for pieces (``coefficients``: pieces × 4 × 8)."""
    header = "Duration," + ",".join(
        f"{axis}^{k}" for axis in ("x", "y", "z", "yaw") for k in range(POLY_DEGREE + 1)
    )
    lines = [header]
    for duration, piece in zip(durations, coefficients, strict=True):
        lines.append(",".join(f"{v:.12g}" for v in [duration, *np.ravel(piece)]))
    return "\n".join(lines) + "\n"


def hermite_pieces(t: Vec, derivatives: Vec) -> Vec:
    """Degree-7 pieces between the times ``t`` matching value and three derivatives at
    both ends: ``derivatives`` is samples × 4 (value, d/dt, d²/dt², d³/dt³) × axes.
    Returns pieces × axes × 8 (ascending powers) — how a smooth curve becomes a
    polynomial file (``missions/trajectories/make.py``)."""
    n = POLY_DEGREE + 1
    out = np.empty((len(t) - 1, derivatives.shape[2], n))
    for i, h in enumerate(np.diff(t)):
        rows = []
        for tau in (0.0, h):
            for order in range(4):
                row = np.zeros(n)
                for k in range(order, n):
                    row[k] = math.perm(k, order) * tau ** (k - order)
                rows.append(row)
        matrix = np.array(rows)
        values = np.concatenate([derivatives[i], derivatives[i + 1]])  # 8 × axes
        out[i] = np.linalg.solve(matrix, values).T
    return out


GUARD_MARGIN = 1.0
"""m around a trajectory's extent (and the origin) that ``fly --trajectory``'s geofence
and altitude limit leave."""


def trajectory_mission(
    path: str | Path,
    frame: str | None = None,
    time_scale: float = 1.0,
    base: Mission | None = None,
    margin: float = GUARD_MARGIN,
) -> tuple[Mission, str]:
    """A mission that takes off to the file's first point's altitude, moves to it, flies
    the file, hovers a second and lands; the controller, gains, vehicle and the rest of
    the guard from ``base`` (else the published gains on sim-bridge's standard airframe),
    the geofence from the trajectory's extent and the origin, ``margin`` m around.
    Returns it with a sentence stating the limits."""
    p = Path(path).resolve()
    curve = load_trajectory(p, frame, time_scale)
    _, position, _, _ = curve.samples(20.0)
    points = np.vstack([position, np.zeros(3)])
    low, high = points.min(axis=0) - margin, points.max(axis=0) + margin
    high[2] = GuardLimits().geofence_max[2]  # down to just below the ground
    altitude = float(-low[2])
    data: dict[str, Any] = tomllib.loads(base.text) if base is not None else {}
    name = f"{p.stem}" if base is None else f"{base.name}-{p.stem}"
    data["mission"] = {"name": name, "description": f"take off, fly {p.name}, land"}
    first = curve.start_position
    segment: dict[str, Any] = {"type": "trajectory", "file": str(p), "time_scale": time_scale}
    if frame:
        segment["frame"] = frame
    data["segment"] = [
        {"type": "takeoff", "altitude": max(0.2, float(-first[2]))},
        segment,
        {"type": "hover", "duration": 1.0},
        {"type": "land"},
    ]
    guard = dict(data.get("guard", {}))
    guard |= {"geofence_min": [float(v) for v in low], "geofence_max": [float(v) for v in high],
              "max_altitude": altitude}  # fmt: skip
    data["guard"] = guard
    source = base.source if base is not None else str(p.with_suffix(".toml"))
    text = dumps(data, f"groundctl fly --trajectory {p}")
    mission = parse_mission(text, source)
    said = (
        f"guard: geofence {_box(low)}..{_box(high)} NED m and max altitude {altitude:.2f} m "
        f"(the trajectory's extent and the origin, {margin:g} m around)"
    )
    return mission, said


def _box(values: Vec) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in values) + "]"
