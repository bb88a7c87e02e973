"""One campaign flight: a row (factors + seed) → the lockstep flight → a result row.
Deterministic: the same row flies the same flight, on any machine with the same code."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

from groundctl.bench.paper import BenchRun, run_outer
from groundctl.bench.scenarios import Scenario
from groundctl.control.types import ConfigError
from groundctl.mission.schema import Disturbance
from groundctl.mission.vehicle_model import VehicleModel
from sim_bridge.identified import VehicleDifference
from sim_bridge.sim import MocapModel

RESULTS: dict[str, str] = {
    "status": "completed, lost (control) or refused (a setting the library refuses)",
    "lost_control": "the guard tripped (the flight core's verdict; it then held and landed)",
    "reason": "the guard's reason (tilt, geofence, on the ground, mocap, diverged), or why refused",
    "lost_at": "s of mission time the guard tripped",
    "duration_s": "s scored",
    "rmse_m": "3-D position RMSE over the mission's tracking window",
    **{
        f"{m}_{a}_m": f"{label} error along {a}"
        for m, label in (("rmse", "RMS"), ("mae", "mean absolute"), ("max", "largest"))
        for a in "xyz"
    },
    **{f"fhat_error_{a}": f"RMS of f̂ − f_true along {a}, m/s²" for a in "xyz"},
    "observer_input": "what the observer reads as known input (commanded, realised, none)",
    "gains_flown": "the set flown: mission gains the scenario file does not write are the "
    "published ones",
    "phases": "the flight core's phases, in order (preflight mission failsafe landing landed)",
    "events": "the flight core's events, 'mission time s: text', one per line",
    "wall_s": "s of wall time the flight took",
    "cpu_s": "s of CPU the flight took",
}
"""What a flight adds to its row."""

WIND_PARAMS = ("SIM_WIND_N", "SIM_WIND_E", "SIM_WIND_D")
PAYLOAD_PARAMS = ("SIM_PLD_MASS", "SIM_PLD_LEN")


def _without(changes: list[Disturbance], names: tuple[str, ...]) -> list[Disturbance]:
    out = []
    for change in changes:
        kept = tuple((n, v) for n, v in change.params if n not in names)
        if kept:
            out.append(dataclasses.replace(change, params=kept))
    return out


def conditions(scenario: Scenario, row: dict[str, Any]) -> Scenario:
    """``scenario`` with the row's wind, turbulence and payload in place of its own
    (those the row leaves ``None`` stay as the file has them)."""
    changes = list(scenario.mission.disturbances)
    extra: list[Disturbance] = []
    if row["wind_speed"] is not None:
        changes = _without(changes, WIND_PARAMS)
        speed, heading = row["wind_speed"], math.radians(row["wind_direction_deg"])
        north, east = speed * math.cos(heading), speed * math.sin(heading)
        extra.append(
            Disturbance(
                0.0,
                (("SIM_WIND_N", north), ("SIM_WIND_E", east), ("SIM_WIND_D", 0.0)),
                f"wind {speed:g} m/s",
            )
        )
    if row["turbulence"] is not None:
        changes = _without(changes, ("SIM_TURB_W20",))
        extra.append(
            Disturbance(
                0.0, (("SIM_TURB_W20", row["turbulence"]),), f"turbulence {row['turbulence']:g} m/s"
            )
        )
    if row["payload_mass"] is not None:
        changes = _without(changes, PAYLOAD_PARAMS)
        if row["payload_mass"] > 0:
            extra.append(
                Disturbance(
                    row["payload_at"],
                    (
                        ("SIM_PLD_LEN", row["payload_length"]),
                        ("SIM_PLD_MASS", row["payload_mass"]),
                    ),
                    f"payload {row['payload_mass']:g} kg",
                )
            )
    schedule = sorted(changes + extra, key=lambda c: c.at)
    mission = dataclasses.replace(scenario.mission, disturbances=schedule)
    return dataclasses.replace(scenario, mission=mission)


def fly_row(
    row: dict[str, Any],
    scenario: Scenario,
    overrides: dict[str, Any] | None = None,
    vehicle: VehicleModel | None = None,
) -> dict[str, Any]:
    """Fly one campaign row on ``scenario`` (the one its ``scenario`` names), for at most
    its ``duration``; ``overrides`` are the tuned gains when ``gains`` is ``tuned``;
    ``vehicle`` is the vehicle file its ``vehicle`` names (then flown in place of the
    scenario's 6-DOF vehicle). Returns the row with :data:`RESULTS` added."""
    wall, cpu = time.perf_counter(), time.process_time()
    gains = row["gains"]
    difference = VehicleDifference(
        row.get("hover_thrust_error", 0.0),
        row.get("loop_frequency_error", 0.0),
        row.get("loop_delay_error", 0.0),
    )
    try:
        if row.get("vehicle") and vehicle is None:
            raise ConfigError(f"the vehicle file {row['vehicle']} was not given to the flight")
        run: BenchRun | None = run_outer(
            conditions(scenario, row),
            row["controller"],
            "published" if gains == "realised" else gains,
            row["seed"],
            truncate=row["duration"],
            overrides=overrides,
            observer="realised" if gains == "realised" else None,
            model_error=(
                row["mass_error"],
                row["inertia_error"],
                row["thrust_error"],
                row["motor_tau_error"],
            ),
            mocap=MocapModel(
                position_noise=row["mocap_noise"],
                latency=row["mocap_latency"],
                dropout=row["mocap_dropout"],
            ),
            inner_loop=row["inner_loop"],
            vehicle_file=vehicle if row.get("vehicle") else None,
            difference=difference,
        )
        refused = ""
    except ConfigError as err:  # e.g. gains the discretisation refuses at this rate
        run, refused = None, str(err)
    out = dict(row)
    own = row["controller"] in scenario.mission.controller_configs
    out["gains_flown"] = "published" if gains == "mission" and not own else gains
    nan3 = [math.nan] * 3
    if run is None:
        out |= {
            "status": "refused",
            "lost_control": False,
            "reason": refused,
            "lost_at": math.nan,
            "duration_s": 0.0,
            "rmse_m": math.nan,
            "observer_input": "none",
            "phases": "",
            "events": "",
        }
        axes, fhat = {"rmse": nan3, "mae": nan3, "max": nan3}, nan3
    else:
        out |= {
            "status": "lost" if run.lost_control else "completed",
            "lost_control": run.lost_control,
            "reason": run.reason,
            "lost_at": run.lost_at,
            "duration_s": run.duration_s,
            "rmse_m": run.rmse_m,
            "observer_input": run.observer_input,
            "phases": " ".join(run.phases),
            "events": "\n".join(f"{t:.3f} s: {text}" for t, text in run.events),
        }
        axes = {"rmse": run.rmse_axes_m, "mae": run.mae_m, "max": run.max_err_m}
        fhat = run.f_hat_rms_error or nan3
    for metric, values in axes.items():
        out |= {f"{metric}_{a}_m": float(v) for a, v in zip("xyz", values, strict=True)}
    out |= {f"fhat_error_{a}": float(v) for a, v in zip("xyz", fhat, strict=True)}
    out["wall_s"] = time.perf_counter() - wall
    out["cpu_s"] = time.process_time() - cpu
    return out
