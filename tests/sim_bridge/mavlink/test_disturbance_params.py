"""SIM_* parameters change the simulated world live: the channel a mission's
disturbance schedule and the console's wind panel use."""

from __future__ import annotations

import numpy as np
import pytest

from groundctl.control.types import ConfigError
from sim_bridge.mavlink.vehicle import PX4Vehicle, VehicleOptions
from sim_bridge.sim import SimulationConfig


@pytest.fixture
def vehicle() -> PX4Vehicle:
    # udpout to a port nobody reads: no traffic is exchanged in these tests
    return PX4Vehicle(
        VehicleOptions(
            SimulationConfig(initial_position=(1.0, 2.0, 0.0)), "udpout:127.0.0.1:9", None
        )
    )


def test_wind_is_one_source_replaced_on_each_change(vehicle: PX4Vehicle) -> None:
    vehicle.set_param("SIM_WIND_N", 3.0)
    vehicle.set_param("SIM_WIND_E", -1.0)
    winds = [w for w in vehicle.sim.wind if w.name == "sim-wind"]
    assert len(winds) == 1
    assert np.allclose(winds[0].sample(np.zeros(1))[0], [3.0, -1.0, 0.0])
    vehicle.set_param("SIM_WIND_N", 0.0)
    vehicle.set_param("SIM_WIND_E", 0.0)
    assert not [w for w in vehicle.sim.wind if w.name == "sim-wind"]


def test_fan_turbulence_payload_and_motor_fault(vehicle: PX4Vehicle) -> None:
    vehicle.set_param("SIM_FAN_SPD", 4.5)
    fan = next(w for w in vehicle.sim.wind if w.name == "sim-fan")
    assert fan.position == pytest.approx((0.0, 2.0, -0.9))  # 1 m on -x of the start point
    vehicle.set_param("SIM_TURB_W20", 5.0)
    assert {w.name for w in vehicle.sim.wind} >= {"sim-fan", "sim-turbulence"}
    vehicle.set_param("SIM_PLD_MASS", 0.5)
    assert vehicle.sim.payloads["sim-payload"].mass == 0.5
    vehicle.set_param("SIM_PLD_LEN", 0.3)  # re-hung on a longer cable
    assert vehicle.sim.payloads["sim-payload"].length == pytest.approx(0.3)
    vehicle.set_param("SIM_PLD_MASS", 0.0)
    assert "sim-payload" not in vehicle.sim.payloads
    vehicle.set_param("SIM_MOT2_EFF", 0.7)
    assert vehicle.sim.efficiency[1] == pytest.approx(0.7)


def test_out_of_range_disturbance_changes_nothing(vehicle: PX4Vehicle) -> None:
    with pytest.raises(ConfigError):
        vehicle.set_param("SIM_FAN_SPD", 40.0)
    assert not vehicle.sim.wind
    assert vehicle.params["SIM_FAN_SPD"] == 0.0


def test_disturbances_given_at_start_apply() -> None:
    started = PX4Vehicle(
        VehicleOptions(api_url="udpout:127.0.0.1:9", gcs_url=None, params={"SIM_WIND_E": 2.0})
    )
    assert [w.name for w in started.sim.wind] == ["sim-wind"]


def test_the_fan_can_be_aimed_and_only_disturbances_apply(vehicle: PX4Vehicle) -> None:
    vehicle.set_param("SIM_FAN_SPD", 3.6)
    vehicle.set_param("SIM_FAN_N", -2.0)  # at the far side of a circle, say
    fan = next(w for w in vehicle.sim.wind if w.name == "sim-fan")
    assert fan.position == pytest.approx((-2.0, 2.0, -0.9))  # aim (-1, 2), 1 m upstream
    assert [w.name for w in vehicle.sim.wind].count("sim-fan") == 1
    with pytest.raises(ConfigError, match="not a disturbance parameter"):
        vehicle.sim.apply_disturbance_param("SIM_INNER_LOOP", {})
