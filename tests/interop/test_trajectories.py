"""The shipped trajectory missions on PX4 SITL (SIH), each flown after its preflight
(``groundctl fly --preflight``: lockstep flights on the identified vehicle file), the
prediction beside the flight in docs/interop.md:

- ``missions/figure8.toml``: a 2 m figure-8 at 1.0 m/s peak, by cfo-mcpcc and by PX4's
  own position controller given the same position, velocity and acceleration;
- ``missions/lemniscate.toml``: Bernoulli's lemniscate from a sampled file;
- ``missions/saddle.toml``: uav_trajectories' polynomials in Crazyswarm's frame.
"""

from __future__ import annotations

import pytest

from tests.interop.conftest import ROOT, fly

pytestmark = pytest.mark.timeout(3600)
PREDICTED_WITHIN = 0.30
"""The preflight's RMSE p50 within this fraction of the flown RMSE."""


def fly_after_preflight(lab, folder, controller: str, name: str):
    flight = fly(lab, folder, controller, name, mission=ROOT / "missions" / f"{name}.toml",
                 extra=("--preflight",))  # fmt: skip
    assert flight.completed, f"{controller} on {name}: {flight.reason}\n{flight.output[-3000:]}"
    predicted = flight.metrics["preflight_rmse_p50_m"]
    assert flight.metrics["preflight_loss"] == 0.0
    return flight, predicted


def test_cfo_mcpcc_flies_the_figure8_as_predicted(lab, tmp_path):
    flight, predicted = fly_after_preflight(lab, tmp_path, "cfo-mcpcc", "figure8")
    assert flight.rmse <= 0.05
    assert abs(predicted - flight.rmse) <= PREDICTED_WITHIN * flight.rmse, (predicted, flight.rmse)


def test_px4s_own_position_controller_flies_the_figure8(lab, tmp_path):
    """From position, velocity and acceleration setpoints (acceleration PX4's
    feed-forward); its preflight flies sim-bridge's model of mc_pos_control."""
    flight, predicted = fly_after_preflight(lab, tmp_path, "px4-position", "figure8")
    assert abs(predicted - flight.rmse) <= PREDICTED_WITHIN * flight.rmse, (predicted, flight.rmse)


@pytest.mark.parametrize("name", ["lemniscate", "saddle"])
def test_the_trajectory_files_fly_as_predicted(lab, tmp_path, name):
    flight, predicted = fly_after_preflight(lab, tmp_path, "cfo-mcpcc", name)
    assert flight.rmse <= 0.05
    assert abs(predicted - flight.rmse) <= PREDICTED_WITHIN * flight.rmse, (predicted, flight.rmse)
