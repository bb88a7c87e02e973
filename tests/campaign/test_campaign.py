"""Campaigns: the file's validation and sampling, then a real local Ray flying
``small.toml`` (24 short flights) — stopped by SIGINT halfway and rerun (nothing lost,
nothing repeated), each stored row flown again in-process to the same result, and the
report's figures against the database's own SQL."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from groundctl.bench.campaign.flight import conditions, fly_row
from groundctl.bench.campaign.report import report, summarise, wilson
from groundctl.bench.campaign.runner import _ray, measure_scaling, run_campaign
from groundctl.bench.campaign.spec import load_campaign, parse_campaign
from groundctl.bench.campaign.store import ResultStore, StoreError
from groundctl.mission.schema import MissionError

HERE = Path(__file__).resolve().parent
SMALL = HERE / "small.toml"
ROOT = HERE.parents[1]


@pytest.mark.parametrize(
    ("old", "new", "where"),
    [
        ("wind_speed = [0.0, 6.0]", "wind_speed = [0.0, 26.0]",
         r"small\.toml:19: arm\.wind_speed: must be in \[0, 20\], got 26\.0"),
        ('controller = ["cfo-mcpcc", "px4-pid"]', 'controller = ["cfo-mcpcc", "pid"]',
         r"small\.toml:12: factors\.controller: must be one of .*got 'pid'"),
        ("seeds = 3", "seeds = 0", r"small\.toml:8: campaign\.seeds: must be a whole number"),
        ("payload_at = 3.0", "payload_time = 3.0", r"small\.toml:24: arm\.payload_time: unknown"),
        ("mass_error = { low = -0.2, high = 0.2 }", "mass_error = { low = 0.2, high = -0.2 }",
         r"small\.toml:14: factors\.mass_error: needs low < high"),
        ('scenario = "wind-path"', 'scenario = "wind-tunnel"',
         r"small\.toml:18: arm\.scenario: .*inner \(stand\) scenario"),
        ('sampling = "grid"', 'sampling = "sobol"', r"small\.toml:7: campaign\.sampling"),
    ],
)  # fmt: skip
def test_a_broken_campaign_file_names_file_line_and_field(old: str, new: str, where: str) -> None:
    text = SMALL.read_text()
    assert old in text
    with pytest.raises(MissionError, match=where):
        parse_campaign(text.replace(old, new), str(SMALL), HERE)


def test_a_grid_flies_every_cell_seeds_times_with_ranges_drawn_per_flight() -> None:
    campaign = load_campaign(SMALL)
    rows = campaign.rows()
    assert len(rows) == 2 * (2 * 2 * 3)  # arms × (controllers × levels × seeds)
    assert len({r["flight_id"] for r in rows}) == len(rows)
    assert len({r["seed"] for r in rows}) == len(rows)
    wind = [r for r in rows if r["arm"] == 0]
    assert {(r["controller"], r["wind_speed"]) for r in wind} == {
        (c, w) for c in ("cfo-mcpcc", "px4-pid") for w in (0.0, 6.0)
    }
    assert all(r["payload_mass"] is None and r["gains"] == "mission" for r in wind)
    assert all(-0.2 <= r["mass_error"] <= 0.2 and -0.2 <= r["thrust_error"] <= 0.2 for r in rows)
    assert len({r["mass_error"] for r in rows}) == len(rows)
    again = parse_campaign(SMALL.read_text(), str(SMALL), HERE).rows()
    assert [r["flight_id"] for r in again] == [r["flight_id"] for r in rows]


def test_a_latin_hypercube_puts_one_draw_in_every_stratum_of_every_factor() -> None:
    text = SMALL.read_text().replace(
        'sampling = "grid"\nseeds = 3', 'sampling = "latin-hypercube"\nflights = 10'
    )
    campaign = parse_campaign(text, str(SMALL), HERE)
    rows = [r for r in campaign.rows() if r["arm"] == 0]
    assert len(rows) == 10
    for name in ("mass_error", "thrust_error"):
        strata = sorted(int((r[name] + 0.2) / 0.4 * 10) for r in rows)
        assert strata == list(range(10)), name
    # levels: each of the two is drawn in half the flights
    assert sorted(r["wind_speed"] for r in rows) == [0.0] * 5 + [6.0] * 5


def test_the_wilson_interval_against_its_closed_form() -> None:
    low, high = wilson(0, 20)
    assert low == 0.0 and high == pytest.approx(1.959964**2 / (20 + 1.959964**2), rel=1e-6)
    assert wilson(10, 20) == pytest.approx((0.2993, 0.7007), abs=1e-4)  # the textbook figures
    assert wilson(1, 10) == pytest.approx((0.0179, 0.4042), abs=1e-4)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        a = math.nan if a is None else a
        b = math.nan if b is None else b
        return (math.isnan(a) and math.isnan(b)) or a == b
    return bool(a == b)


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """``small.toml`` flown by the command on a local Ray, SIGINT once at least 6 flights
    are stored, then rerun to the end in-process."""
    out = tmp_path_factory.mktemp("campaign") / "small"
    command = [sys.executable, "-m", "groundctl.cli", "campaign", str(SMALL), "--out", str(out),
               "--workers", "2"]  # fmt: skip
    process = subprocess.Popen(command, cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                               text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))  # fmt: skip
    assert process.stderr is not None
    seen = []
    for line in process.stderr:
        seen.append(line)
        done = re.search(r" (\d+)/24 ", line)
        if done and int(done.group(1)) >= 6:
            process.send_signal(signal.SIGINT)
            break
    try:
        stdout, rest = process.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        process.kill()
        stdout, rest = process.communicate()
        pytest.fail("no exit 120 s after SIGINT:\n" + "".join(seen) + rest + stdout)
    assert process.returncode == 130, "".join(seen) + rest + stdout
    assert "run the same command again" in stdout
    store = ResultStore(out, read_only=True)
    first = store.rows()
    store.close()
    campaign = load_campaign(SMALL)
    summary = run_campaign(campaign, out, workers=2, tell=lambda _: None)
    store = ResultStore(out, read_only=True)
    rows = store.rows()
    runs = store.runs()
    store.close()
    return {"out": out, "first": first, "rows": rows, "runs": runs, "summary": summary,
            "campaign": campaign}  # fmt: skip


def test_a_stopped_campaign_resumes_losing_and_repeating_nothing(flown: dict[str, Any]) -> None:
    first, rows = flown["first"], flown["rows"]
    assert 6 <= len(first) < 24
    assert len(rows) == 24
    assert len({r["flight_id"] for r in rows}) == 24
    assert {r["flight_id"] for r in rows} == {r["flight_id"] for r in flown["campaign"].rows()}
    by_id = {r["flight_id"]: r for r in rows}
    for before in first:  # kept as stored, not flown again
        assert by_id[before["flight_id"]] == before
    summary = flown["summary"]
    assert summary.before == len(first) and summary.flown == 24 - len(first)
    assert [r["stopped"] for r in flown["runs"]] == [True, False]
    assert sum(r["flights"] for r in flown["runs"]) == 24


def test_a_stored_row_flies_again_to_the_same_result(flown: dict[str, Any]) -> None:
    campaign = flown["campaign"]
    rows = flown["rows"]
    picked = [rows[0], rows[len(rows) // 2], rows[-1]]
    for stored in picked:
        row = {k: stored[k] for k in (*campaign.rows()[0].keys(),)}
        again = fly_row(row, campaign.scenarios[row["scenario"]])
        for key in ("status", "lost_control", "reason", "rmse_m", "rmse_x_m", "max_z_m",
                    "mae_y_m", "fhat_error_x", "lost_at"):  # fmt: skip
            assert _same(again[key], stored[key]), (key, again[key], stored[key])


def test_a_flight_whose_guard_trips_records_the_guard_the_hold_and_the_landing() -> None:
    """PX4-PID in a 20 m/s wind tilts past the guard's limit within 2 s: the row's loss
    and its time are the flight core's guard, and what followed is in the row, as on the
    vehicle: PX4 held, was asked to land after land_after_hold, landed and disarmed."""
    campaign = load_campaign(SMALL)
    gale = {"controller": "px4-pid", "gains": "published", "wind_speed": 20.0}
    row = dict(campaign.rows()[0]) | gale
    out = fly_row(row, campaign.scenarios[row["scenario"]])
    assert out["status"] == "lost" and out["lost_control"]
    assert out["phases"] == "preflight mission failsafe landing landed"
    events = out["events"].splitlines()
    guard = next(i for i, e in enumerate(events) if "mission → failsafe: GUARD: " in e)
    assert float(events[guard].split(" s:")[0]) == pytest.approx(out["lost_at"], abs=1e-3)
    assert out["reason"].split(" at t = ")[0] in events[guard]
    after = [e.split(": ", 1)[1] for e in events[guard + 1 :]]
    assert after[0] == "hold: accepted" and after[1].startswith("failsafe → landing")
    assert "land: accepted" in after and after[-1] == "landing → landed: landed and disarmed"


def test_the_report_matches_the_database(flown: dict[str, Any]) -> None:
    import duckdb

    out = flown["out"]
    db = duckdb.connect(str(out / "flights.duckdb"), read_only=True)
    expected = db.execute(
        "SELECT controller, count(*), sum(CAST(lost_control AS INTEGER)), "
        "quantile_cont(rmse_m, 0.5) FILTER (WHERE NOT lost_control), "
        "quantile_cont(rmse_m, 0.95) FILTER (WHERE NOT lost_control) "
        "FROM flights WHERE status != 'refused' GROUP BY controller ORDER BY controller"
    ).fetchall()
    db.close()
    body, plots = report(out, out / "plots")
    for controller, n, lost, median, p95 in expected:
        group = [r for r in flown["rows"] if r["controller"] == controller]
        summary = summarise(group)
        assert (summary.flights, summary.lost) == (n, lost)
        assert summary.rmse_median == pytest.approx(median, rel=1e-12)
        assert summary.rmse_p95 == pytest.approx(p95, rel=1e-12)
        low, high = wilson(lost, n)
        gains = "mission" if controller == "cfo-mcpcc" else "mission (= published)"
        line = (f"| {gains} | {controller} | {n} | {lost} | {lost / n:.3f} [{low:.3f}, "
                f"{high:.3f}] | {median:.4f} | {p95:.4f} |")  # fmt: skip
        assert line in body
    assert {p.name for p in plots} == {"campaign-wind-speed.png", "campaign-payload-mass.png",
                                       "campaign-model-error.png"}  # fmt: skip
    assert all(p.stat().st_size > 10_000 for p in plots)


def test_scaling_is_measured_on_the_same_flights_and_kept(tmp_path: Path) -> None:
    campaign = load_campaign(SMALL)
    result = measure_scaling(campaign, 4, tell=lambda _: None)
    assert result.flights == 4
    assert result.serial_per_s > 0 and all(result.ray_per_s[k] > 0 for k in (1, 2))
    store = ResultStore(tmp_path)
    store.add_scaling(result.flights, result.serial_per_s, result.ray_per_s, result.startup_s)
    store.close()
    store = ResultStore(tmp_path, read_only=True)
    assert store.scaling()[0]["ray2_per_s"] == pytest.approx(result.ray_per_s[2])
    store.close()


def test_a_rows_conditions_replace_only_what_it_sets_in_the_scenarios_schedule() -> None:
    campaign = load_campaign(SMALL)
    row = next(r for r in campaign.rows() if r["arm"] == 1 and r["payload_mass"] == 0.6)
    payload = campaign.scenarios["payload-path"]
    assert [c.params for c in payload.mission.disturbances] == [
        (("SIM_PLD_LEN", 0.15), ("SIM_PLD_MASS", 0.5))
    ]
    changed = conditions(payload, row | {"wind_speed": 3.0, "wind_direction_deg": 90.0})
    schedule = [(c.at, dict(c.params)) for c in changed.mission.disturbances]
    assert schedule[0][0] == 0.0
    assert schedule[0][1]["SIM_WIND_N"] == pytest.approx(0.0, abs=1e-12)
    assert schedule[0][1]["SIM_WIND_E"] == pytest.approx(3.0)
    assert schedule[1] == (3.0, {"SIM_PLD_LEN": 0.15, "SIM_PLD_MASS": 0.6})
    none = conditions(payload, row | {"payload_mass": 0.0})
    assert none.mission.disturbances == []
    kept = conditions(payload, row | {"payload_mass": None})
    assert kept.mission.disturbances == payload.mission.disturbances


def test_without_ray_the_command_says_how_to_get_it(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from groundctl.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` sees uninstalled
    with pytest.raises(StoreError, match=r'pip install -e "\.\[campaign\]"'):
        _ray()
    assert main(["campaign", str(SMALL), "--out", str(tmp_path / "out")]) == 2
    assert 'campaigns run on Ray: pip install -e ".[campaign]"' in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_run_is_on_record_with_its_flights_even_when_it_never_ends(tmp_path: Path) -> None:
    """A kill leaves the run as it was at its last commit: stopped, its flights counted."""
    rows = load_campaign(SMALL).rows()[:3]
    results = [r | {"status": "completed", "lost_control": False, "wall_s": 0.1} for r in rows]
    store = ResultStore(tmp_path)
    store.start_run(2, "local")
    store.add(results[:2])
    store.add(results[2:])
    with pytest.raises(Exception, match=r"(?i)constraint|duplicate"):
        store.add(results[:1])  # a flight is never stored twice
    store.close()  # no end_run: what SIGKILL leaves
    store = ResultStore(tmp_path, read_only=True)
    (run,) = store.runs()
    assert run["flights"] == 3 and run["stopped"] and run["workers"] == 2
    assert len(store.rows()) == 3
    store.close()


@pytest.mark.parametrize(
    "path", sorted((ROOT / "missions" / "campaigns").glob("*.toml")), ids=lambda p: p.name
)
def test_every_shipped_campaign_validates(path: Path) -> None:
    campaign = load_campaign(path)
    rows = campaign.rows()
    assert len({r["flight_id"] for r in rows}) == len(rows)
    if path.stem == "paper-robustness":  # the shipped campaign: ≥ 2,000 flights
        assert len(rows) == 2400


def test_tuned_gains_are_the_bounded_re_tune_kept_beside_the_store(tmp_path: Path) -> None:
    """``gains = "tuned"`` flies the bench's re-tune, found on Ray once and reused."""
    import json

    from groundctl.bench.tuning import tune

    text = (
        '[campaign]\nname = "tuned"\nseeds = 2\nduration = 4.0\n\n[factors]\n'
        'controller = "px4-pid"\ngains = "tuned"\nscenario = "wind-path"\nwind_speed = 0.0\n'
    )
    campaign = parse_campaign(text, "tuned.toml", HERE)
    run_campaign(campaign, tmp_path, workers=1, tell=lambda _: None)
    kept = json.loads((tmp_path / "tuned.json").read_text())
    assert kept == {"px4-pid": json.loads(json.dumps(tune("px4-pid").overrides))}
    made = (tmp_path / "tuned.json").stat().st_mtime_ns
    more = parse_campaign(text.replace("seeds = 2", "seeds = 3"), "tuned.toml", HERE)
    summary = run_campaign(more, tmp_path, workers=1, tell=lambda _: None)
    assert (summary.before, summary.flown) == (2, 1)
    assert (tmp_path / "tuned.json").stat().st_mtime_ns == made
    store = ResultStore(tmp_path, read_only=True)
    rows = store.rows()
    store.close()
    assert {r["gains_flown"] for r in rows} == {"tuned"}
    assert all(json.loads(r["overrides"]) == kept["px4-pid"] for r in rows)
