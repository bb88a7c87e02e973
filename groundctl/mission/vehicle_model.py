"""What groundctl knows of a vehicle (a vehicle file, TOML): the hover thrust and the
attitude loop, as ``groundctl identify`` measures them.

No mass is needed: the outer loop uses ``T_max/m`` only (``b_z u_z = −U/m`` with
``U = thrust·T_max``, eq. 6), which is ``g/h`` for the normalised hover thrust ``h``, so
:meth:`VehicleModel.known_model` takes ``m = 1`` and ``T_max = g/h``. A mass that is off
changes nothing; a hover thrust that is off is a gain error the observers absorb.

Missions name one with ``[vehicle] model = "vehicles/NAME.toml"`` (relative to the
mission file); ``groundctl fly --model FILE`` overrides it. With an attitude loop in the
file, every flight is first checked against it (:mod:`groundctl.control.stability`).
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.types import ConfigError, G, KnownModel
from groundctl.mission.schema import MissionError, read_tables


@dataclass(frozen=True)
class VehicleModel:
    name: str
    hover_thrust: float
    """Normalised thrust that hovers the vehicle (PX4's MPC_THR_HOVER)."""
    attitude_loop: AttitudeLoopModel | None = None
    source: str = ""
    fit_error: float = math.nan
    """The attitude loop's fit error (``[identification] tilt_fit_error``): how far the
    measured response strays from the model, relative."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hover_thrust) and 0.05 <= self.hover_thrust <= 0.95):
            raise ConfigError(f"hover thrust must be in [0.05, 0.95], got {self.hover_thrust!r}")

    def known_model(self) -> KnownModel:
        """``T_max/m = g/h`` with ``m = 1``: all the outer loop needs."""
        return KnownModel(mass=1.0, max_thrust=G / self.hover_thrust)


def load_vehicle_model(path: str | Path) -> VehicleModel:
    """A vehicle file; errors name the file, line and field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise MissionError(f"{p}: cannot read vehicle model: {err.strerror}") from None
    reader, data = read_tables(text, str(p), {"model", "attitude_loop", "identification"})
    model = data.get("model", {})
    reader.only("model", model, {"name", "hover_thrust"})
    if "hover_thrust" not in model:
        raise reader.fail("a vehicle model needs hover_thrust", "", "model")
    hover = reader.number("model", model, "hover_thrust")
    loop = None
    if "attitude_loop" in data:
        table = data["attitude_loop"]
        known = {f.name for f in fields(AttitudeLoopModel)}
        reader.only("attitude_loop", table, known)
        values: dict[str, Any] = {}
        for key in table:
            number = reader.number("attitude_loop", table, key, positive=False)
            values[key] = int(number) if key == "order" else number
        try:
            loop = AttitudeLoopModel(**values)
        except ConfigError as err:
            raise reader.fail(str(err), "", "attitude_loop") from None
    fit = data.get("identification", {}).get("tilt_fit_error")
    fit_error = float(fit) if isinstance(fit, int | float) and math.isfinite(fit) else math.nan
    try:
        return VehicleModel(str(model.get("name", p.stem)), hover, loop, str(p), fit_error)
    except ConfigError as err:
        raise reader.fail(str(err), "hover_thrust", "model") from None


def vehicle_model_toml(model: VehicleModel, identification: dict[str, Any]) -> str:
    """The vehicle file for ``model``, with what identified it (``identification``:
    scalars and lists of numbers) and where and when."""

    def value(v: Any) -> str:
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, float):
            return f"{v:.6g}"
        return str(v)

    lines = [
        f"# {model.name}: written by groundctl identify on {platform.node()}, "
        f"{time.strftime('%Y-%m-%d %H:%M')}",
        "[model]",
        f"name = {value(model.name)}",
        f"hover_thrust = {value(model.hover_thrust)}",
    ]
    if model.attitude_loop is not None:
        lines += ["", "[attitude_loop]"]
        lines += [f"{f.name} = {value(getattr(model.attitude_loop, f.name))}"
                  for f in fields(AttitudeLoopModel)]  # fmt: skip
    lines += ["", "[identification]"]
    lines += [f"{key} = {value(v)}" for key, v in identification.items()]
    return "\n".join(lines) + "\n"
