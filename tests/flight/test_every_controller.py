"""Every controller flies a lap of the circle over sim-bridge's PX4 loop on PX4 SIH's
airframe (the loop that reproduces PX4 SITL's attitude response), through the flight core
and the simulated autopilot, after the stability check a flight runs before arming
against the identified vehicle file. The live shell carries no controller specifics (its
flights over the wire are tests/e2e's: cfo-mcpcc and nladrc there), so what differs from
controller to controller is flown here, in lockstep."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundctl.control import stability
from groundctl.control.filters import VelocityFilter
from groundctl.control.registry import CONTROLLERS, make_controller
from groundctl.flight.core import FlightPlan, Phase
from groundctl.logs.metrics import tracking_metrics
from groundctl.mission.schema import parse_mission
from groundctl.mission.vehicle_model import load_vehicle_model
from labspec.vehicle import PRESETS
from sim_bridge import lockstep
from sim_bridge.inner.attitude import InnerLoopConfig
from sim_bridge.sim import MocapModel, Simulation, SimulationConfig

MISSIONS = Path(__file__).parents[2] / "missions"
ONE_LAP = parse_mission((MISSIONS / "circle.toml").read_text().replace("laps = 2", "laps = 1"),
                        str(MISSIONS / "circle.toml"))  # fmt: skip
VEHICLE_FILE = load_vehicle_model(MISSIONS / "vehicles" / "sim-bridge-px4-sih.toml")


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_flies_the_circle_over_the_px4_loop_after_the_check(name: str) -> None:
    model = VEHICLE_FILE.known_model()
    config = ONE_LAP.config_for(name)
    rate = ONE_LAP.rate_hz or CONTROLLERS[name].rate_hz
    assert VEHICLE_FILE.attitude_loop is not None
    plant = stability.Plant(model, VEHICLE_FILE.attitude_loop, rate, stability.MeasurementPath(),
                            VelocityFilter)  # fmt: skip
    assert stability.check(name, config, plant).ok, "refused before arming"
    sim = Simulation(SimulationConfig(vehicle=PRESETS["px4-sih"], inner=InnerLoopConfig(kind="px4"),
                                      transport_delay=0.01, seed=4))  # fmt: skip
    plan = FlightPlan.for_mission(ONE_LAP, rate, model.hover_thrust)
    flight = lockstep.fly(sim, make_controller(name, model, 1.0 / rate, config), plan,
                          MocapModel(seed=4))  # fmt: skip
    assert flight.outcome.kind == "completed", flight.outcome.summary
    assert flight.phases[-1] == Phase.LANDED
    log = flight.log
    rmse = tracking_metrics(log.t_outer, flight.truth, log.reference, plan.tracking_window)
    # flown, not just survived: it followed the circle, within the lag the published
    # LADRC gains give (k_A1 = 0.3 lags a 0.5 rad/s circle by ~0.9 m)
    assert rmse["rmse_m"] < 1.2  # type: ignore[operator]
    if name in ("cfo-mcpcc", "ieso-mcpcc"):
        assert rmse["rmse_m"] < 0.04  # type: ignore[operator]
