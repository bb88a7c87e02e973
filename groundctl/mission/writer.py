"""Missions written by groundctl (``groundctl tune --write``): the source mission's
tables, with gains replaced and the vehicle file named, as TOML that
:func:`groundctl.mission.schema.load_mission` reads back to the same mission."""

from __future__ import annotations

import json
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"a mission holds finite numbers only, got {value!r}")
        return repr(float(f"{value:.6g}"))  # 0.98, not 0.9799999999999999
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise ValueError(f"cannot write {type(value).__name__} {value!r} into a mission")


def _table(path: str, table: Mapping[str, Any], out: list[str], array: bool = False) -> None:
    out.append(f"[[{path}]]" if array else f"[{path}]")
    nested = []
    for key, value in table.items():
        tables = isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value)
        if isinstance(value, Mapping) or tables:
            nested.append((key, value))
        else:
            out.append(f"{key} = {_value(value)}")
    out.append("")
    for key, value in nested:
        if isinstance(value, list):
            for item in value:
                _table(f"{path}.{key}", item, out, array=True)
        else:
            _table(f"{path}.{key}", value, out)


def dumps(data: Mapping[str, Any], header: str = "") -> str:
    """``data`` (tables and arrays of tables at the top, as a mission has) as TOML."""
    out = [f"# {line}" if line else "#" for line in header.splitlines()]
    if out:
        out.append("")
    for key, value in data.items():
        if isinstance(value, list):
            for item in value:
                _table(key, item, out, array=True)
        else:
            _table(key, value, out)
    return "\n".join(out).rstrip() + "\n"


def with_gains(
    source: Path,
    gains: Mapping[str, Mapping[str, Any]],
    out: Path,
    vehicle_file: Path | None = None,
    header: str = "",
) -> str:
    """The mission at ``source`` with ``gains`` (controller → overrides; each table's
    ``why`` kept in the override) in ``[controller.gains]`` for its own controller and
    ``[gains.NAME]`` for the others, its vehicle file ``vehicle_file`` (relative to
    where ``out`` will be), as TOML text for ``out``."""
    data = tomllib.loads(source.read_text(encoding="utf-8"))
    own = data.get("controller", {}).get("name")
    for name, overrides in gains.items():
        values = {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()}
        if name == own:
            table = data["controller"].setdefault("gains", {})
        else:
            table = data.setdefault("gains", {}).setdefault(name, {})
        table.update(values)
    if vehicle_file is not None:
        relative = os.path.relpath(vehicle_file.resolve(), out.resolve().parent)
        data.setdefault("vehicle", {})["model"] = relative
    return dumps(data, header)
