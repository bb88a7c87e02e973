"""The paper's experiments as scenario files: each loads, validates, and runs (truncated)
for every controller it compares; bench output is deterministic for a seed."""

from __future__ import annotations

import json
import math

import pytest

from groundctl.bench.paper import format_tables, run_bench
from groundctl.bench.scenarios import all_scenarios, load_scenario
from groundctl.cli import main
from groundctl.mission.schema import MissionError

PAPER_EXPERIMENTS = {
    "payload-roll",
    "payload-path",
    "wind-tunnel",
    "hover-fan",
    "wind-path",
    "gust-path",
}


def test_every_experiment_of_the_paper_has_a_scenario_with_its_figures():
    assert set(all_scenarios()) == PAPER_EXPERIMENTS
    for name in PAPER_EXPERIMENTS:
        scenario = load_scenario(name)
        assert scenario.paper, name  # the paper's figures are stored beside the setup
        assert "cfo-mcpcc" in next(iter(scenario.paper.values()))


@pytest.mark.parametrize("name", sorted(PAPER_EXPERIMENTS))
def test_every_scenario_runs_for_every_controller_it_compares(name):
    scenario = load_scenario(name)
    runs = run_bench([scenario], truncate=6.0)
    compared = {r.controller for r in runs}
    assert compared == set(scenario.controllers())
    for run in runs:
        assert run.duration_s > 0 or run.lost_control  # a guard's trip ends the scoring
        if scenario.kind == "outer":
            assert {r.gains for r in runs} == {"published", "mission"}
            assert math.isfinite(run.rmse_m) or run.lost_control
        elif scenario.metric == "roll_mae":
            assert math.isfinite(run.roll_mae_deg)
        else:
            assert run.levels_flown
    table = format_tables([scenario], runs)
    assert table.startswith(f"## {name}") and "cfo-mcpcc" in table


def test_bench_json_is_the_same_twice_for_a_seed(tmp_path, capsys):
    outputs = []
    for i in range(2):
        out = tmp_path / f"bench-{i}.json"
        args = ["bench", "gust-path", "--controllers", "cfo-mcpcc,px4-pid", "--truncate", "8"]
        assert main([*args, "--json", str(out)]) == 0
        outputs.append(out.read_text())
    assert outputs[0] == outputs[1]
    runs = json.loads(outputs[0])["scenarios"]
    # cfo-mcpcc: published under both observer readings, and mission; px4-pid: no
    # observer, and beside its literal self the variant given a_d
    flown = {(r["label"], r["gains"], r["observer_input"]) for r in runs}
    assert flown == {
        ("cfo-mcpcc", "published", "commanded"), ("cfo-mcpcc", "published", "realised"),
        ("cfo-mcpcc", "mission", "realised"), ("px4-pid", "published", "none"),
        ("px4-pid + a_d", "published", "none"), ("px4-pid", "mission", "none"),
    }  # fmt: skip
    for run in runs:  # DESIGN 7's fields
        assert {"rmse_m", "mae_m", "max_err_m", "lost_control", "duration_s"} <= set(run)
    printed = capsys.readouterr()
    assert "| cfo-mcpcc | mission | realised |" in printed.out and "[####" in printed.err
    assert "published, commanded, seed 0" in printed.err


def test_a_broken_scenario_is_refused_with_its_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[[segment]]\ntype = "hover"\nduration = 5\n[scenario]\nkind = "inner"\nmetric = "rmse"\n'
    )
    with pytest.raises(MissionError, match=r"bad.toml:6: scenario.metric: an inner scenario"):
        load_scenario(bad)
    with pytest.raises(MissionError, match="no scenario 'nope'"):
        load_scenario("nope")


def test_sweeps_vary_only_their_knob(tmp_path):
    from groundctl.bench.sweeps import SWEEPS, format_sweep, plot_sweep, run_sweep

    runs = run_sweep("wind", ["px4-pid"], "published", truncate=6.0)
    assert [v for v, _ in runs] == list(SWEEPS["wind"][2])
    rmse = [r.rmse_m for _, r in runs]
    assert rmse[-1] > rmse[0]  # PX4-PID has no disturbance estimate: more wind, more error
    assert "| px4-pid |" in format_sweep("wind", runs)
    assert plot_sweep("wind", runs, tmp_path).stat().st_size > 0
