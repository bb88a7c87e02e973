"""Campaign flights on a vehicle file (its identified attitude loop over a point mass):
the factors of the identification's uncertainty, the same flight ``groundctl preflight``
flies for the same conditions, errors that name the field."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from groundctl.bench.campaign.flight import fly_row
from groundctl.bench.campaign.spec import parse_campaign
from groundctl.bench.campaign.store import ResultStore
from groundctl.bench.preflight import draws, fly_draw
from groundctl.mission.schema import MissionError, load_mission
from groundctl.mission.vehicle_model import load_vehicle_model

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"
SPEC = """
[campaign]
name = "on-a-file"
seed = 3
sampling = "random"
flights = 2

[factors]
scenario = "figure8.toml"
controller = "cfo-mcpcc"
gains = "mission"
vehicle = "vehicles/px4-sih.toml"
hover_thrust_error = { low = -0.1, high = 0.1 }
"""


def _campaign(text: str = SPEC):  # type: ignore[no-untyped-def]
    return parse_campaign(text, "on-a-file.toml", MISSIONS)


def test_a_row_on_a_vehicle_file_flies_what_preflight_flies_for_its_conditions() -> None:
    campaign = _campaign()
    mission = load_mission(MISSIONS / "figure8.toml")
    vehicle = load_vehicle_model(MISSIONS / "vehicles" / "px4-sih.toml")
    draw = dataclasses.replace(draws(mission, 1, 5)[0], wind_speed=0.0)
    row = campaign.rows()[0] | {
        "seed": draw.seed, "hover_thrust_error": draw.hover_thrust_error,
        "loop_frequency_error": draw.frequency_error, "loop_delay_error": draw.delay_error,
        "mocap_noise": draw.mocap_noise, "mocap_dropout": draw.mocap_dropout,
        "wind_speed": 0.0,
    }  # fmt: skip
    flown = fly_row(
        row, campaign.scenarios["figure8.toml"], None, campaign.vehicles[row["vehicle"]]
    )
    preflown = fly_draw(mission, vehicle, "cfo-mcpcc", draw)
    assert flown["status"] == "completed" and not preflown["lost"]
    assert flown["rmse_m"] == pytest.approx(preflown["rmse_m"], rel=1e-9)
    # and it is not the 6-DOF vehicle's flight
    six_dof = fly_row(dict(row, vehicle=None, hover_thrust_error=0.0, loop_frequency_error=0.0,
                           loop_delay_error=0.0), campaign.scenarios["figure8.toml"])  # fmt: skip
    assert six_dof["rmse_m"] != pytest.approx(flown["rmse_m"], rel=1e-3)


def test_the_identifications_uncertainty_is_drawn_per_flight_and_is_part_of_its_identity() -> None:
    rows = _campaign().rows()
    assert len({r["hover_thrust_error"] for r in rows}) == 2
    assert all(-0.1 <= r["hover_thrust_error"] <= 0.1 for r in rows)
    assert len({r["flight_id"] for r in rows}) == 2
    plain = _campaign(SPEC.replace('vehicle = "vehicles/px4-sih.toml"\n', "").replace(
        "hover_thrust_error = { low = -0.1, high = 0.1 }\n", ""))  # fmt: skip
    assert {r["flight_id"] for r in plain.rows()}.isdisjoint({r["flight_id"] for r in rows})


def test_a_vehicle_file_without_its_loop_or_missing_is_an_error_naming_the_field(
    tmp_path: Path,
) -> None:
    with pytest.raises(MissionError, match=r"factors\.vehicle: .*nowhere\.toml"):
        _campaign(SPEC.replace("vehicles/px4-sih.toml", "vehicles/nowhere.toml"))
    bare = tmp_path / "bare.toml"
    bare.write_text('[model]\nname = "bare"\nhover_thrust = 0.5\n')
    with pytest.raises(MissionError, match=r"factors\.vehicle: .*attitude_loop"):
        _campaign(SPEC.replace("vehicles/px4-sih.toml", str(bare)))


def test_the_6dof_model_errors_are_refused_on_a_vehicle_file() -> None:
    campaign = _campaign()
    row = campaign.rows()[0] | {"mass_error": 0.1}
    out = fly_row(row, campaign.scenarios["figure8.toml"], None, campaign.vehicles[row["vehicle"]])
    assert out["status"] == "refused"
    assert "hover_thrust_error" in out["reason"]


def test_a_vehicle_file_row_is_stored_with_its_file(tmp_path: Path) -> None:
    campaign = _campaign()
    row = campaign.rows()[0] | {"mass_error": 0.1}  # refused at once: no flight to wait for
    out = fly_row(row, campaign.scenarios["figure8.toml"], None, campaign.vehicles[row["vehicle"]])
    store = ResultStore(tmp_path)
    try:
        store.add([out])
        (stored,) = store.rows()
    finally:
        store.close()
    assert stored["vehicle"] == "vehicles/px4-sih.toml"
    assert stored["hover_thrust_error"] == pytest.approx(row["hover_thrust_error"])
