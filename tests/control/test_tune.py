"""``groundctl tune``'s search: what it returns keeps the margins on every axis, predicts
at least as well as every other set it found that does, and changes the observer input
where the commanded one cannot keep them; its mission reads back with those gains."""

from __future__ import annotations

import tomllib
from pathlib import Path

from groundctl.bench.design_model import circle
from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.filters import VelocityFilter
from groundctl.control.prediction import predict
from groundctl.control.registry import make_config, with_overrides
from groundctl.control.stability import MeasurementPath, Plant, check
from groundctl.control.tune import axis_overrides, tune
from groundctl.control.types import KnownModel, Reference
from groundctl.mission.schema import load_mission
from groundctl.mission.writer import with_gains

ROOT = Path(__file__).resolve().parents[2]
MODEL = KnownModel(mass=2.0, max_thrust=40.0)
SLOW = AttitudeLoopModel(order=1, delay=0.03, time_constant=0.25, thrust_time_constant=0.05)
PLANT = Plant(MODEL, SLOW, 100.0, MeasurementPath(), lambda: VelocityFilter(20.0))


class Circle:
    duration = 20.0

    def at(self, t: float) -> Reference:
        return circle(t)


def test_the_chosen_set_keeps_the_margins_and_predicts_best_of_those_that_do() -> None:
    config = make_config("px4-pid")
    tuned = tune("px4-pid", config, PLANT, Circle(), (8.0, 20.0))
    assert tuned.best is not None and tuned.frontier
    chosen = with_overrides(config, tuned.best.overrides, "px4-pid")
    assert check("px4-pid", chosen, PLANT).ok  # measured again from scratch
    again = predict("px4-pid", chosen, PLANT, Circle(), (8.0, 20.0))
    assert again.rmse == tuned.best.prediction.rmse  # deterministic: the same flight
    assert all(tuned.best.prediction.rmse <= c.prediction.rmse for c in tuned.frontier)
    assert tuned.before_prediction is not None
    assert tuned.best.prediction.rmse < tuned.before_prediction.rmse  # it found better


def test_per_axis_scales_split_vector_gains_and_refuse_scalar_ones() -> None:
    config = make_config("cfo-mcpcc")
    split = axis_overrides("cfo-mcpcc", (1.0, 1.0, 0.5, 2.0), config)
    assert split is not None
    assert split["k_v"] == [config.k_v[0], config.k_v[1], 0.5 * config.k_v[2]]
    assert split["observer_omega"][2] == 2.0 * config.observer_omega[2]
    assert axis_overrides("ladrc", (1.0, 1.0, 0.5, 0.5), make_config("ladrc")) is None
    pid = axis_overrides("px4-pid", (2.0, 1.0, 0.5, 1.0), make_config("px4-pid"))
    assert pid is not None and pid["xy_p"] == 2.0 * 0.95 and pid["z_p"] == 0.5 * 1.0


def test_a_tuned_mission_reads_back_with_its_gains_and_vehicle_file(tmp_path: Path) -> None:
    source = ROOT / "missions" / "circle.toml"
    model = ROOT / "missions" / "vehicles" / "px4-sih.toml"
    gains = {"cfo-mcpcc": {"k_v": [2.0, 2.0, 1.5], "observer_input": "realised", "why": "test"},
             "ladrc": {"k_a1": 1.2}}  # fmt: skip
    out = tmp_path / "tuned" / "circle-tuned.toml"
    out.parent.mkdir()
    out.write_text(with_gains(source, gains, out, model, "tuned\nfor a test"))
    tuned, original = load_mission(out), load_mission(source)
    assert tuned.config_for("cfo-mcpcc").k_v == (2.0, 2.0, 1.5)
    assert tuned.config_for("cfo-mcpcc").k_p == original.config_for("cfo-mcpcc").k_p
    assert tuned.config_for("ladrc").k_a1 == 1.2
    assert tuned.config_for("nladrc") == original.config_for("nladrc")
    assert Path(tuned.vehicle_model or "").resolve() == model.resolve()
    assert tuned.segments == original.segments and tuned.guard == original.guard
    assert out.read_text().startswith("# tuned\n# for a test\n")
    tomllib.loads(out.read_text())
