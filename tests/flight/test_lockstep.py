"""The lockstep flight goes through the flight core and the simulated autopilot: the
guard's hold and landing happen in the simulator as on the vehicle, another source's mode
change ends groundctl's authority, and a flight's loss and its time are the core's."""

from __future__ import annotations

import numpy as np

from groundctl.control.registry import make_controller
from groundctl.flight.core import FlightPlan, Phase
from groundctl.mission.schema import parse_mission
from labspec.vehicle import PRESETS
from sim_bridge import lockstep
from sim_bridge.mavlink import modes
from sim_bridge.sim import MocapModel, Simulation, SimulationConfig

VEHICLE = PRESETS["standard"]
MODEL = VEHICLE.known_model()
HOVER = """
[mission]
name = "hover"
[controller]
name = "cfo-mcpcc"
[controller.gains]
k_v = [2.0, 2.0, 2.0]
observer_omega = [1.0, 1.0, 1.0]
[[segment]]
type = "takeoff"
altitude = 1.0
[[segment]]
type = "hover"
duration = 10.0
[[segment]]
type = "land"
[guard]
land_after_hold = 1.5
{extra}
"""


def fly(extra: str = "", name: str = "cfo-mcpcc", **options: object) -> lockstep.LockstepFlight:
    mission = parse_mission(HOVER.format(extra=extra), "<test>")
    controller = make_controller(name, MODEL, 0.01, mission.config_for(name))
    plan = FlightPlan.for_mission(mission, 100.0, MODEL.hover_thrust)
    sim = Simulation(SimulationConfig(vehicle=VEHICLE, transport_delay=0.01, seed=1))
    return lockstep.fly(sim, controller, plan, MocapModel(seed=1), **options)  # type: ignore[arg-type]


def test_a_guard_trip_holds_then_lands_in_the_simulator_and_is_the_flights_loss() -> None:
    """A gust pushes the hovering vehicle out of a tight fence: the core's guard trips,
    PX4's Hold holds it (its own position controller, in the simulator), the core lands
    it after land_after_hold, PX4 lands and disarms; the loss is the guard's, at its time."""
    gust = "geofence_max = [0.08, 5.0, 0.5]\n[[disturbance]]\nat = 6.0\nwind = [9.0, 0.0, 0.0]\n"
    flight = fly(gust)
    outcome = flight.outcome
    assert outcome.kind == "lost" and outcome.reason.startswith("geofence")
    assert 6.0 < outcome.at < 8.0
    assert flight.phases == (Phase.PREFLIGHT, Phase.MISSION, Phase.FAILSAFE, Phase.LANDING,
                             Phase.LANDED)  # fmt: skip
    tripped = flight.event_time("GUARD: geofence")
    assert tripped == outcome.at and flight.event_time("hold: accepted") == tripped
    landing = flight.event_time("failsafe → landing")
    assert abs(landing - tripped - 1.5) < 0.02
    assert flight.event_time("landed and disarmed") > landing
    log = flight.log
    during_hold = (log.t > tripped + 0.5) & (log.t < landing)
    assert np.all(-log.position[during_hold, 2] > 0.7)  # held up, not dropped
    assert log.landed[-1] and not log.landed[during_hold].any()
    assert log.t_outer[-1] < tripped + 0.02  # no setpoint of groundctl's after the trip


def test_another_sources_hold_mid_mission_ends_groundctls_authority_in_the_simulator() -> None:
    """Another station's Hold at t = 5 s, then its Land at 8 s: the core yields at once,
    sends nothing more (the autopilot's last target stays what it was), PX4 holds, then
    lands and disarms on the other station's word; the flight ends yielded."""
    targets: list[object] = []
    others = [
        (5.0, lambda ap: ap.request_mode(modes.HOLD)),
        (6.0, lambda ap: targets.append(ap.offboard)),
        (8.0, lambda ap: ap.request_mode(modes.LAND)),
        (9.0, lambda ap: targets.append(ap.offboard)),
    ]
    flight = fly(others=others)
    assert flight.outcome.kind == "yielded"
    assert flight.outcome.reason == "HOLD by another source at t = 5.0 s"
    assert flight.phases[-1] == Phase.YIELDED
    assert targets[0] is targets[1]  # nothing reached the vehicle after the yield
    assert flight.log.t_outer[-1] < 5.0 + 0.02
    assert not any(said.startswith(("land:", "hold:")) for _, said in flight.events)
    assert flight.event_time("the vehicle disarmed") > 8.0 and flight.log.landed[-1]


def test_a_completed_flight_leaves_px4_holding_on_the_ground_ready_for_the_next() -> None:
    """Hold, then Land: PX4 returns to the mode Land came from once it has disarmed, and
    left in OFFBOARD (Land straight from the mission) it would refuse the next arming."""
    flight = fly()
    assert flight.outcome.kind == "completed" and flight.left_in == "HOLD"
    said = [text for _, text in flight.events]
    assert said.index("hold: accepted") < said.index("land: accepted")


def test_the_autopilots_own_position_controller_flies_as_a_flights_controller() -> None:
    flight = fly(name="px4-position")
    assert flight.outcome.kind == "completed"
    hovering = (flight.log.t_outer > 5.0) & (flight.log.t_outer < 12.0)
    error = flight.truth[hovering] - flight.log.reference[hovering]
    assert np.abs(error).max() < 0.1  # PX4's position controller, in the simulator
    assert np.isnan(flight.log.setpoint[hovering, 0]).all()  # no attitude of groundctl's
