"""A campaign file (TOML, ``missions/campaigns/``): the factors of a set of lockstep
flights and how to sample them, validated like a mission file (file, line, field).

::

    [campaign]
    name = "…"
    seed = 2026                 # the campaign's: every flight's seed derives from it
    sampling = "grid"           # grid | latin-hypercube | random
    seeds = 20                  # grid: flights per cell, each with its own seed
    flights = 500               # latin-hypercube / random: draws per arm
    duration = 20.0             # optional: fly the first s of each mission only

    [factors]                   # for every flight (an arm's own replace them)
    controller = ["cfo-mcpcc", "ladrc"]     # a list: levels (a grid axis)
    mass_error = { low = -0.2, high = 0.2 } # a range: drawn per flight
    mocap_latency = 0.005                   # a value: constant

    [[arm]]                     # optional: sub-campaigns, each its own factors
    scenario = "wind-path"
    wind_speed = [0.0, 4.0, 8.0]

A grid flies every combination of the levels, ``seeds`` times; ranges are drawn
uniformly from each flight's seed. The other samplings draw ``flights`` points per arm,
levels uniformly among themselves and ranges over their interval (Latin hypercube:
stratified in every factor). A flight is its row: every factor's value and its seed.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.bench.scenarios import SCENARIO_DIR, Scenario, load_scenario
from groundctl.control.registry import FLIGHT_CONTROLLERS
from groundctl.mission.schema import FieldReader, MissionError, read_tables
from groundctl.mission.vehicle_model import VehicleModel, load_vehicle_model

CAMPAIGN_DIR = Path(__file__).resolve().parents[3] / "missions" / "campaigns"
SAMPLINGS = ("grid", "latin-hypercube", "random")
GAIN_SETS = ("published", "mission", "tuned", "realised")
"""``published``: Tables 2–4 and PX4's defaults; ``mission``: the scenario file's;
``tuned``: the bounded re-tune of ``groundctl.bench.tuning``; ``realised``: the
published gains with the observer reading the realised virtual control."""


@dataclass(frozen=True)
class Factor:
    """One thing a campaign varies: its kind, limits and the value flights take when the
    file does not set it (``None``: what the scenario's own file says)."""

    name: str
    kind: str
    """``choice`` (one of ``choices``) or ``number`` (in ``[low, high]``)."""
    default: Any
    doc: str
    low: float = -math.inf
    high: float = math.inf
    choices: tuple[str, ...] = ()
    keyed_at_default: bool = True
    """Part of a flight's identity (:func:`flight_id`) even at its default: the factors a
    campaign had from the start. One added later enters it only when set, so the flights
    stored before it keep their identity."""


FACTORS: dict[str, Factor] = {
    f.name: f
    for f in (
        Factor(
            "scenario",
            "choice",
            None,
            "an outer scenario of missions/paper, or a mission file relative to the campaign file",
        ),
        Factor(
            "controller",
            "choice",
            None,
            "the outer-loop controller",
            choices=tuple(FLIGHT_CONTROLLERS),
        ),
        Factor("gains", "choice", "published", "gain set", choices=GAIN_SETS),
        Factor(
            "inner_loop",
            "choice",
            "cfo",
            "the vehicle's attitude loop: CFO-MCPCC or PX4's attitude P + rate PID",
            choices=("cfo", "px4"),
        ),
        Factor(
            "wind_speed",
            "number",
            None,
            "m/s of constant wind from the start (replaces the scenario's)",
            0.0,
            20.0,
        ),
        Factor(
            "wind_direction_deg",
            "number",
            0.0,
            "° from north (x) towards east the wind blows to",
            -360.0,
            360.0,
        ),
        Factor(
            "turbulence",
            "number",
            None,
            "m/s Dryden wind at 20 ft, its realisation the flight's seed (replaces the scenario's)",
            0.0,
            30.0,
        ),
        Factor(
            "payload_mass",
            "number",
            None,
            "kg slung payload (replaces the scenario's; 0: none)",
            0.0,
            2.0,
        ),
        Factor("payload_length", "number", 0.15, "m payload cable", 0.01, 2.0),
        Factor("payload_at", "number", 4.0, "s of mission time the payload is hung", 0.0, 600.0),
        Factor(
            "mass_error",
            "number",
            0.0,
            "fraction the flown mass differs from the description the controllers keep",
            -0.5,
            0.5,
        ),
        Factor("inertia_error", "number", 0.0, "fraction, the three moments of inertia", -0.5, 0.5),
        Factor("thrust_error", "number", 0.0, "fraction, the rotor thrust coefficient", -0.5, 0.5),
        Factor("motor_tau_error", "number", 0.0, "fraction, both motor time constants", -0.5, 1.0),
        Factor("mocap_noise", "number", 0.0003, "m position noise per axis (σ)", 0.0, 0.05),
        Factor("mocap_latency", "number", 0.005, "s from exposure to the loop", 0.0, 0.1),
        Factor("mocap_dropout", "number", 0.0, "probability a frame is lost", 0.0, 0.9),
        Factor(
            "vehicle",
            "file",
            None,
            "a vehicle file (relative to the campaign file): fly its identified attitude loop "
            "over a point mass instead of the scenario's 6-DOF vehicle",
            keyed_at_default=False,
        ),
        Factor(
            "hover_thrust_error",
            "number",
            0.0,
            "vehicle file: fraction the true hover thrust is off the file's",
            -0.5,
            0.5,
            keyed_at_default=False,
        ),
        Factor(
            "loop_frequency_error",
            "number",
            0.0,
            "vehicle file: fraction the attitude loop's natural frequency is off",
            -0.5,
            0.5,
            keyed_at_default=False,
        ),
        Factor(
            "loop_delay_error",
            "number",
            0.0,
            "vehicle file: s added to the attitude loop's delay",
            -0.05,
            0.05,
            keyed_at_default=False,
        ),
    )
}
REQUIRED = ("scenario", "controller")
CAMPAIGN_KEYS = {"name", "description", "seed", "sampling", "seeds", "flights", "duration"}


@dataclass(frozen=True)
class Levels:
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Interval:
    low: float
    high: float


Setting = Any | Levels | Interval
"""A factor in a file: a value, :class:`Levels` or an :class:`Interval`."""


@dataclass(frozen=True)
class Campaign:
    name: str
    description: str
    source: str
    text: str
    seed: int
    sampling: str
    seeds: int
    flights: int
    duration: float | None
    arms: list[dict[str, Setting]]
    scenarios: dict[str, Scenario] = field(repr=False)
    """Each arm's scenario, loaded (by the name its rows carry)."""
    vehicles: dict[str, VehicleModel] = field(default_factory=dict, repr=False)
    """The vehicle files the rows name, loaded (by the name the rows carry)."""

    def rows(self) -> list[dict[str, Any]]:
        """Every flight of the campaign, in a fixed order: its factors, ``seed``,
        ``duration`` (s, ``None``: the whole mission), ``arm`` and ``flight_id`` (a
        digest of the factors, seed and duration: the key a rerun resumes by)."""
        out: list[dict[str, Any]] = []
        for index, arm in enumerate(self.arms):
            out += _grid(self, index, arm) if self.sampling == "grid" else _draws(self, index, arm)
        return out


def flight_id(row: dict[str, Any]) -> str:
    """A flight's identity: its factors, seed and (if the campaign cuts flights short)
    duration; nothing else."""
    key = {name: row.get(name, f.default) for name, f in FACTORS.items()
           if f.keyed_at_default or row.get(name, f.default) != f.default}  # fmt: skip
    key["seed"] = row["seed"]
    if row["duration"] is not None:
        key["duration"] = row["duration"]
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def _derived_seed(campaign_seed: int, *path: int) -> int:
    digest = hashlib.sha256("/".join(map(str, (campaign_seed, *path))).encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


def _row(campaign: Campaign, arm: int, values: dict[str, Any], seed: int) -> dict[str, Any]:
    row = {name: values.get(name, factor.default) for name, factor in FACTORS.items()}
    row["seed"] = seed
    row["duration"] = campaign.duration
    row["arm"] = arm
    row["flight_id"] = flight_id(row)
    return row


def _grid(campaign: Campaign, arm_index: int, arm: dict[str, Setting]) -> list[dict[str, Any]]:
    fixed = {k: v for k, v in arm.items() if not isinstance(v, Levels | Interval)}
    axes = [(k, v.values) for k, v in arm.items() if isinstance(v, Levels)]
    ranges = sorted((k, v) for k, v in arm.items() if isinstance(v, Interval))
    rows = []
    for cell, combo in enumerate(itertools.product(*(values for _, values in axes))):
        for replicate in range(campaign.seeds):
            seed = _derived_seed(campaign.seed, arm_index, cell, replicate)
            rng = np.random.default_rng(seed)
            drawn = {k: float(r.low + (r.high - r.low) * rng.random()) for k, r in ranges}
            values = fixed | dict(zip((k for k, _ in axes), combo, strict=True)) | drawn
            rows.append(_row(campaign, arm_index, values, seed))
    return rows


def _draws(campaign: Campaign, arm_index: int, arm: dict[str, Setting]) -> list[dict[str, Any]]:
    fixed = {k: v for k, v in arm.items() if not isinstance(v, Levels | Interval)}
    varied = sorted((k, v) for k, v in arm.items() if isinstance(v, Levels | Interval))
    n = campaign.flights
    rng = np.random.default_rng(_derived_seed(campaign.seed, arm_index))
    if campaign.sampling == "latin-hypercube":  # one point per stratum of every factor
        unit = np.array([rng.permutation(n) for _ in varied]).T + rng.random((n, len(varied)))
        unit = unit / n
    else:
        unit = rng.random((n, len(varied)))
    rows = []
    for i in range(n):
        values = dict(fixed)
        for j, (name, setting) in enumerate(varied):
            u = float(unit[i, j])
            if isinstance(setting, Levels):
                values[name] = setting.values[
                    min(int(u * len(setting.values)), len(setting.values) - 1)
                ]
            else:
                values[name] = setting.low + (setting.high - setting.low) * u
        rows.append(_row(campaign, arm_index, values, _derived_seed(campaign.seed, arm_index, i)))
    return rows


def _setting(reader: FieldReader, table: str, index: int, key: str, value: Any) -> Setting:
    factor = FACTORS[key]

    def one(v: Any) -> Any:
        if factor.kind == "file":
            if not isinstance(v, str) or not v.endswith(".toml"):
                raise reader.fail(f"must be a .toml file, got {v!r}", key, table, index)
            return v
        if factor.kind == "choice":
            if not isinstance(v, str):
                raise reader.fail(f"must be a name, got {v!r}", key, table, index)
            if factor.choices and v not in factor.choices:
                raise reader.fail(
                    f"must be one of {', '.join(factor.choices)}, got {v!r}", key, table, index
                )
            return v
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise reader.fail(f"must be a number, got {v!r}", key, table, index)
        if not factor.low <= v <= factor.high:
            raise reader.fail(
                f"must be in [{factor.low:g}, {factor.high:g}], got {v!r}", key, table, index
            )
        return float(v)

    if isinstance(value, list):
        if not value:
            raise reader.fail("an empty list of levels", key, table, index)
        levels = tuple(one(v) for v in value)
        if len(set(levels)) != len(levels):
            raise reader.fail(f"repeats a level: {value!r}", key, table, index)
        return Levels(levels)
    if isinstance(value, dict):
        if factor.kind != "number" or set(value) != {"low", "high"}:
            raise reader.fail("a range is { low = …, high = … } of a number", key, table, index)
        low, high = one(value["low"]), one(value["high"])
        if not low < high:
            raise reader.fail(f"needs low < high, got {low:g}, {high:g}", key, table, index)
        return Interval(low, high)
    return one(value)


def _whole(reader: FieldReader, meta: dict[str, Any], key: str, low: int) -> int:
    value = meta[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise reader.fail(f"must be a whole number >= {low}, got {value!r}", key, "campaign")
    return value


def _scenario(reader: FieldReader, name: str, folder: Path, table: str, index: int) -> Scenario:
    path = folder / name if name.endswith(".toml") else SCENARIO_DIR / f"{name}.toml"
    if not path.exists():
        known = ", ".join(p.stem for p in sorted(SCENARIO_DIR.glob("*.toml")))
        raise reader.fail(
            f"no scenario {name!r} (known: {known}, or a mission file)", "scenario", table, index
        )
    scenario = load_scenario(path)
    if scenario.kind != "outer":
        raise reader.fail(
            f"{name!r} is an inner (stand) scenario; a campaign flies outer ones",
            "scenario",
            table,
            index,
        )
    return scenario


def _vehicle_file(
    reader: FieldReader, name: str, folder: Path, table: str, index: int
) -> VehicleModel:
    try:
        vehicle = load_vehicle_model(folder / name)
    except (MissionError, OSError) as err:
        raise reader.fail(f"{name}: {err}", "vehicle", table, index) from None
    if vehicle.attitude_loop is None:
        raise reader.fail(f"{name} has no [attitude_loop] (groundctl identify writes it)",
                          "vehicle", table, index)  # fmt: skip
    return vehicle


def parse_campaign(text: str, source: str = "<campaign>", folder: Path | None = None) -> Campaign:
    """Validate a campaign file's text; raises :class:`MissionError` naming the field."""
    reader, data = read_tables(text, source, {"campaign", "factors", "arm"})
    meta = data.get("campaign", {})
    reader.only("campaign", meta, CAMPAIGN_KEYS)
    if "name" not in meta:
        raise reader.fail("a campaign needs a name", "", "campaign")
    sampling = meta.get("sampling", "grid")
    if sampling not in SAMPLINGS:
        raise reader.fail(
            f"must be one of {', '.join(SAMPLINGS)}, got {sampling!r}", "sampling", "campaign"
        )
    seed = _whole(reader, meta, "seed", 0) if "seed" in meta else 0
    seeds = _whole(reader, meta, "seeds", 1) if "seeds" in meta else 1
    flights = _whole(reader, meta, "flights", 1) if "flights" in meta else 0
    if sampling != "grid" and not flights:
        raise reader.fail(f"{sampling} sampling needs flights = N", "sampling", "campaign")
    if sampling == "grid" and "flights" in meta:
        raise reader.fail(
            "a grid flies every cell `seeds` times; flights is for the other samplings",
            "flights",
            "campaign",
        )
    duration = reader.number("campaign", meta, "duration") if "duration" in meta else None

    shared = data.get("factors", {})
    reader.only("factors", shared, set(FACTORS))
    base = {k: _setting(reader, "factors", 0, k, v) for k, v in shared.items()}
    arms_data = data.get("arm", [{}])
    if not isinstance(arms_data, list):
        raise reader.fail("arms are [[arm]] tables", "arm")
    arms: list[dict[str, Setting]] = []
    scenarios: dict[str, Scenario] = {}
    vehicles: dict[str, VehicleModel] = {}
    folder = folder or Path(".")
    for i, arm_data in enumerate(arms_data):
        reader.only("arm", arm_data, set(FACTORS), i)
        arm = base | {k: _setting(reader, "arm", i, k, v) for k, v in arm_data.items()}
        for key in REQUIRED:
            if key not in arm:
                where = ("arm", i) if "arm" in data else ("factors", 0)
                raise reader.fail(f"every flight needs a {key}", "", *where)
        table, index = ("arm", i) if "scenario" in arm_data else ("factors", 0)
        names = (
            arm["scenario"].values if isinstance(arm["scenario"], Levels) else (arm["scenario"],)
        )
        for name in names:
            if name not in scenarios:
                scenarios[name] = _scenario(reader, name, folder, table, index)
        files = arm.get("vehicle")
        for name in files.values if isinstance(files, Levels) else (files,) if files else ():
            if name not in vehicles:
                where = ("arm", i) if "vehicle" in arm_data else ("factors", 0)
                vehicles[name] = _vehicle_file(reader, name, folder, *where)
        arms.append(arm)
    campaign = Campaign(
        str(meta["name"]),
        str(meta.get("description", "")),
        source,
        text,
        seed,
        sampling,
        seeds,
        flights,
        duration,
        arms,
        scenarios,
        vehicles,
    )
    if not campaign.rows():
        raise reader.fail("no flights", "", "campaign")
    return campaign


def load_campaign(path: str | Path) -> Campaign:
    """A campaign by path, or by name (``missions/campaigns/NAME.toml``)."""
    p = Path(path)
    if p.suffix != ".toml" and not p.exists():
        p = CAMPAIGN_DIR / f"{path}.toml"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise MissionError(f"{p}: cannot read: {err.strerror}") from None
    return parse_campaign(text, str(p), p.parent)
