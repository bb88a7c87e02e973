"""groundctl preflight: lockstep flights on the vehicle file's identified loop."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundctl.bench.campaign.report import wilson
from groundctl.bench.preflight import draws, fly_draw, preflight
from groundctl.control.attitude_loop import simulate
from groundctl.control.rotations import quat_from_euler
from groundctl.mission.schema import parse_mission
from groundctl.mission.vehicle_model import load_vehicle_model
from sim_bridge.identified import IdentifiedConfig, IdentifiedVehicle, VehicleDifference
from sim_bridge.sim import Setpoint

ROOT = Path(__file__).resolve().parents[2]
PX4 = load_vehicle_model(ROOT / "missions" / "vehicles" / "px4-sih.toml")
CIRCLE = ROOT / "missions" / "circle.toml"


def test_the_vehicle_tilts_as_its_identified_loop_does():
    """The realised roll under a held step is attitude_loop.simulate's, exactly."""
    loop = PX4.attitude_loop
    vehicle = IdentifiedVehicle(IdentifiedConfig(PX4.hover_thrust, loop))
    vehicle.send(Setpoint(quat_from_euler(0.0, 0.0, 0.0), 0.8))
    vehicle.advance(0.5)  # off the ground
    assert not vehicle.landed
    start = vehicle.time
    vehicle.send(Setpoint(quat_from_euler(0.1, 0.0, 0.0), PX4.hover_thrust))
    rolls, times = [], []
    for _ in range(200):
        vehicle.advance(vehicle.dt_inner)
        times.append(vehicle.time - start)
        w, x, y, z = vehicle.x[6:10]
        rolls.append(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    # the step is commanded at 0, after a rest on 0
    t = np.concatenate([[-vehicle.dt_inner, 0.0], times])
    command = np.concatenate([[0.0], np.full(len(times) + 1, 0.1)])
    expected = simulate(loop, t, command)[2:]
    assert np.max(np.abs(np.array(rolls) - expected)) < 1e-9


def test_a_vehicle_that_differs_from_its_file():
    changed = VehicleDifference(0.1, -0.15, 0.01).loop(PX4.attitude_loop)
    assert changed.natural_frequency == pytest.approx(0.85 * PX4.attitude_loop.natural_frequency)
    assert changed.delay == pytest.approx(PX4.attitude_loop.delay + 0.01)
    # 10 % more hover thrust: the vehicle sinks at the file's hover thrust
    vehicle = IdentifiedVehicle(IdentifiedConfig(PX4.hover_thrust, PX4.attitude_loop,
                                                 VehicleDifference(0.1)))  # fmt: skip
    vehicle.send(Setpoint(quat_from_euler(0.0, 0.0, 0.0), 1.0))
    vehicle.advance(0.4)
    vehicle.send(Setpoint(quat_from_euler(0.0, 0.0, 0.0), PX4.hover_thrust))
    before = vehicle.x[5]
    vehicle.advance(1.0)
    assert vehicle.x[5] > before  # NED: sinking speeds up


def circle_mission(folder: Path, rate: float) -> object:
    """Take off, a 1 m circle from samples at ``rate`` rad/s (centripetal acceleration
    ``rate²``), land; the geofence 0.5 m around it."""
    t = np.linspace(0.0, 2 * np.pi / rate, 400)
    n, e = np.cos(rate * t) - 1.0, np.sin(rate * t)
    vn, ve = -rate * np.sin(rate * t), rate * np.cos(rate * t)
    an, ae = -(rate**2) * np.cos(rate * t), -(rate**2) * np.sin(rate * t)
    rows = ["t,north,east,down,v_north,v_east,v_down,a_north,a_east,a_down"]
    rows += [f"{a},{b},{c},-1,{d},{f},0,{g},{h},0"
             for a, b, c, d, f, g, h in zip(t, n, e, vn, ve, an, ae, strict=True)]  # fmt: skip
    (folder / f"circle-{rate:g}.csv").write_text("\n".join(rows) + "\n")
    gains = CIRCLE.read_text().split("[[segment]]")[0]  # circle.toml's controller and gains
    text = gains + (
        "[[segment]]\ntype = 'takeoff'\naltitude = 1.0\n"
        f"[[segment]]\ntype = 'trajectory'\nfile = 'circle-{rate:g}.csv'\nspeed = 2.0\n"
        "[[segment]]\ntype = 'land'\n"
        "[guard]\ngeofence_min = [-2.5, -1.5, -2.5]\ngeofence_max = [0.5, 1.5, 0.5]\n"
    )
    return parse_mission(text, str(folder / f"circle-{rate:g}.toml"))


def test_the_loss_probability_rises_when_the_trajectory_is_sped_up(tmp_path):
    slow = circle_mission(tmp_path, 1.0)  # 1 m/s²: 6° of tilt
    fast = circle_mission(tmp_path, 2.5)  # 6.3 m/s²: the lagging loop tilts past 40°
    (calm,) = preflight(slow, PX4, ["cfo-mcpcc"], flights=4, seed=1, use_ray=False)
    (hard,) = preflight(fast, PX4, ["cfo-mcpcc"], flights=4, seed=1, use_ray=False)
    assert calm.lost == 0 and hard.lost == 4
    assert hard.loss_probability > calm.loss_probability
    assert calm.interval == wilson(0, 4) and hard.interval == wilson(4, 4)
    assert 0.0 < calm.rmse_p50 <= calm.rmse_p95 < 0.3
    assert math.isnan(hard.rmse_p50)  # no flight kept control to be scored
    assert all(row["reason"].startswith("LOST:") for row in hard.rows)


def test_draws_are_the_same_for_a_seed_and_stay_in_their_ranges(tmp_path):
    mission = circle_mission(tmp_path, 1.0)
    first, again = draws(mission, 30, 7), draws(mission, 30, 7)
    assert first == again and draws(mission, 30, 8) != first
    assert all(abs(d.hover_thrust_error) <= 0.1 and abs(d.frequency_error) <= 0.15
               and abs(d.delay_error) <= 0.01 and d.wind_speed == 0.0 for d in first)  # fmt: skip
    row = fly_draw(mission, PX4, "px4-position", first[0])  # PX4's own controller flies too
    assert not row["lost"] and row["rmse_m"] > 0


def test_a_reference_out_of_the_fence_is_refused_not_lost():
    text = ("[[segment]]\ntype = 'takeoff'\naltitude = 1.0\n"
            "[[segment]]\ntype = 'goto'\nposition = [10.0, 0.0, -1.0]\n")  # fmt: skip
    (found,) = preflight(parse_mission(text, "<far>"), PX4, ["cfo-mcpcc"], 2, use_ray=False)
    assert found.flights == 0 and found.lost == 0
    assert "every flight refused before it flew" in found.describe()
    assert "leaves the guard's limits" in found.refused
