"""The paper's experiments as scenario files (DESIGN 4): a mission plus ``[scenario]``
(how the bench flies and scores it) and ``[paper]`` (the figures the paper reports,
as data). Validation names the file, line and field, as for any mission.

Two kinds. ``outer`` scenarios fly the mission with each outer-loop controller in the
lockstep sim, seen through mocap, its disturbance schedule applied as sim-bridge would
(``metric``: ``rmse`` or ``hover``, Table 5's max error and MAE per axis). ``inner``
scenarios put the vehicle on a stand and compare inner loops (``roll_mae`` under a side
payload, ``loss_level`` in a wind tunnel).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundctl.control.registry import CONTROLLERS
from groundctl.control.types import ConfigError
from groundctl.mission.schema import FieldReader, Mission, MissionError, load_mission
from sim_bridge.inner.sensors import InnerSensors

METRICS = {"outer": ("rmse", "hover"), "inner": ("roll_mae", "loss_level")}
INNER_LOOP_OF = {"cfo-mcpcc": "cfo", "ieso-mcpcc": "ieso", "px4-pid": "px4"}
"""Inner scenarios compare the vehicle's attitude loops; a controller name stands for
its attitude loop (PX4-PID for PX4's attitude P + rate PID)."""
PAPER_FIGURES = {
    "rmse": ("rmse_m",),
    "hover": ("max_error_m", "mae_m"),
    "roll_mae": ("roll_mae_deg",),
    "loss_level": ("loss_level",),
}
SCENARIO_DIR = Path(__file__).resolve().parents[2] / "missions" / "paper"


@dataclass(frozen=True)
class Scenario:
    name: str
    mission: Mission
    kind: str
    metric: str
    paper: dict[str, dict[str, Any]]
    """Figure name → controller → the paper's value."""
    options: dict[str, Any] = field(default_factory=dict)
    """Kind-specific settings: ``side_payload`` (kg, m), ``payload_release_deg``,
    ``roll_amplitude_deg``, ``roll_period_s``, ``settle_s``; ``tunnel_levels``,
    ``tunnel_turbulence`` (intensity, integral scale m), ``lost_tilt_deg``; for both,
    ``stand_pivot`` (FRD m from the body origin: the point the stand holds) and the inner
    loop's measurement: ``gyro_noise`` (rad/s per axis), ``attitude_noise_deg``,
    ``estimator_lag`` (s), see :class:`sim_bridge.inner.sensors.InnerSensors`."""

    def controllers(self) -> list[str]:
        """Controllers this scenario can compare."""
        if self.kind == "inner":
            return list(INNER_LOOP_OF)
        return list(CONTROLLERS)


INNER_OPTIONS: dict[str, Any] = {
    "side_payload": None,
    "roll_amplitude_deg": 10.0,
    "roll_period_s": 5.0,
    "settle_s": 2.0,
    "tunnel_levels": None,
    "tunnel_turbulence": None,
    "lost_tilt_deg": 30.0,
    "stand_pivot": None,
    "payload_release_deg": 0.0,
    "gyro_noise": (0.0, 0.0, 0.0),
    "attitude_noise_deg": 0.0,
    "estimator_lag": 0.0,
}


def inner_sensors(options: dict[str, Any]) -> InnerSensors:
    """The inner loop's measurement model from an inner scenario's options."""
    return InnerSensors(
        gyro_noise=options["gyro_noise"],
        attitude_noise_deg=options["attitude_noise_deg"],
        lag=options["estimator_lag"],
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by name (``missions/paper/NAME.toml``) or path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = SCENARIO_DIR / f"{name_or_path}.toml"
        if not path.exists():
            known = ", ".join(p.stem for p in sorted(SCENARIO_DIR.glob("*.toml")))
            raise MissionError(f"no scenario {name_or_path!r} (known: {known})")
    mission = load_mission(path)
    reader = FieldReader(mission.text, str(path))
    spec = dict(mission.bench.get("scenario", {}))
    kind = spec.pop("kind", "outer")
    if kind not in METRICS:
        raise reader.fail(f"must be one of {', '.join(METRICS)}, got {kind!r}", "kind", "scenario")
    metric = spec.pop("metric", METRICS[kind][0])
    if metric not in METRICS[kind]:
        raise reader.fail(
            f"an {kind} scenario scores {' or '.join(METRICS[kind])}, got {metric!r}",
            "metric",
            "scenario",
        )
    options: dict[str, Any] = {}
    if kind == "inner":
        reader.only("scenario", spec, set(INNER_OPTIONS))
        for key, default in INNER_OPTIONS.items():
            if key not in spec:
                options[key] = default
            elif key in ("side_payload", "tunnel_turbulence"):
                options[key] = tuple(reader.vector("scenario", spec, key, 2))
            elif key in ("stand_pivot", "gyro_noise"):
                options[key] = tuple(reader.vector("scenario", spec, key, 3))
            elif key == "tunnel_levels":
                levels = spec[key]
                if not (isinstance(levels, list) and levels) or not all(
                    isinstance(v, int) and 1 <= v <= 5 for v in levels
                ):
                    raise reader.fail(f"must be levels 1..5, got {levels!r}", key, "scenario")
                options[key] = tuple(levels)
            else:
                options[key] = reader.number("scenario", spec, key)
        turbulence = options["tunnel_turbulence"]
        if turbulence is not None and not (0.0 <= turbulence[0] < 1.0 and turbulence[1] > 0.0):
            raise reader.fail(f"must be [intensity in [0, 1), integral scale > 0 m], got "
                              f"{list(turbulence)}", "tunnel_turbulence", "scenario")  # fmt: skip
        if not abs(options["payload_release_deg"]) < 90.0:
            raise reader.fail("must be within ±90°", "payload_release_deg", "scenario")
        try:
            inner_sensors(options)
        except ConfigError as err:  # name the field the message is about
            text = str(err)
            key = next(k for k in ("gyro_noise", "attitude_noise_deg", "lag") if k in text)
            raise reader.fail(text, "estimator_lag" if key == "lag" else key, "scenario") from None
        if metric == "loss_level" and options["tunnel_levels"] is None:
            raise reader.fail("loss_level needs tunnel_levels", "metric", "scenario")
        if metric == "roll_mae" and options["side_payload"] is None:
            raise reader.fail("roll_mae needs side_payload = [kg, m]", "metric", "scenario")
    else:
        reader.only("scenario", spec, set())
    paper = mission.bench.get("paper", {})
    reader.only("paper", paper, set(PAPER_FIGURES[metric]))
    figures: dict[str, dict[str, Any]] = {}
    for figure, values in paper.items():
        if not isinstance(values, dict):
            raise reader.fail("must be a table of controller = value", figure, "paper")
        unknown = [c for c in values if c not in CONTROLLERS]
        if unknown:
            raise reader.fail(f"unknown controller(s) {', '.join(unknown)}", figure, "paper")
        figures[figure] = dict(values)
    return Scenario(mission.name, mission, kind, metric, figures, options)


def all_scenarios() -> list[str]:
    return [p.stem for p in sorted(SCENARIO_DIR.glob("*.toml"))]
