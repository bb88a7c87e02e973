"""The outer tables' ratio to the best baseline and the verdict on the paper's claim
(CFO-MCPCC ≈ 0.55 × the best other controller's error)."""

import math

import pytest

from groundctl.bench.paper import (
    REPRODUCED_WITHIN,
    BenchRun,
    format_tables,
    reference_speed,
    verdict,
)
from groundctl.bench.scenarios import load_scenario

WIND_PATH = load_scenario("wind-path")
CLAIM = 0.052 / 0.097  # the paper's wind-path: CFO-MCPCC over IESO-MCPCC, its best other


def run(controller, rmse, gains="mission", reading="realised", lost=None, label=None):
    return BenchRun(
        "wind-path", controller, gains, 0, lost is not None, lost or "completed", 30.0,
        observer_input=reading, label=label or controller, rmse_m=rmse, rmse_axes_m=[rmse] * 3,
    )  # fmt: skip


def groups(*runs):
    return {(r.label, r.gains, r.observer_input): [r] for r in runs}


@pytest.mark.parametrize(
    ("cfo", "expected"),
    [
        (0.020, "reproduced"),  # 0.50 × the best baseline: as claimed (0.54)
        (0.999 * REPRODUCED_WITHIN * CLAIM * 0.04, "reproduced"),
        (1.001 * REPRODUCED_WITHIN * CLAIM * 0.04, "not reproduced"),  # leads, by less
        (0.050, "reversed"),  # the baseline does better
    ],
)
def test_the_verdict_compares_the_ratio_to_the_best_baseline_with_the_papers(cfo, expected):
    lines = verdict(WIND_PATH, groups(run("cfo-mcpcc", cfo), run("nlmpc", 0.04),
                                      run("ladrc", 0.9)))  # fmt: skip
    assert len(lines) == 1 and f"**{expected}**" in lines[0]
    assert f"{cfo / 0.04:.2f} × the best baseline (nlmpc" in lines[0]
    assert f"paper {CLAIM:.2f}" in lines[0]


def test_a_lost_vehicle_is_not_reproduced_and_a_lost_baseline_is_no_rival():
    lines = verdict(WIND_PATH, groups(
        run("cfo-mcpcc", 1.5, "published", "commanded", lost="tilt 89° at t = 1.0 s"),
        run("cfo-mcpcc", 0.02, "published", "realised"),
        run("nlmpc", 0.01, "published", "commanded", lost="geofence at t = 3.0 s"),
        run("ieso-mcpcc", 0.03, "published", "realised"),
    ))  # fmt: skip
    assert lines[0] == ("- published (commanded): **not reproduced** — cfo-mcpcc lost control "
                        "(tilt 89° at t = 1.0 s).")  # fmt: skip
    assert "**reproduced** — 0.67 × the best baseline (ieso-mcpcc" in lines[1]


def test_the_table_gives_each_row_its_ratio_and_the_reference_speed():
    table = format_tables(
        [WIND_PATH],
        [
            run("cfo-mcpcc", 0.02),
            run("nlmpc", 0.04),
            run("px4-pid", 0.1, lost="tilt 45° at t = 2.0 s"),
        ],
    )
    assert "(reference up to 0.50 m/s)" in table.splitlines()[0]
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines()
            if line.startswith("| ") and "---" not in line}  # fmt: skip
    assert "| 0.50 |" in rows["cfo-mcpcc"] and "| 1.00 |" in rows["nlmpc"]
    assert "| — |" in rows["px4-pid"] and "LOST (tilt 45° at t = 2.0 s)" in rows["px4-pid"]
    assert "- mission (realised): **reproduced**" in table


def test_the_reference_speed_is_the_helix_s():
    assert reference_speed(WIND_PATH) == pytest.approx(math.hypot(0.5, 0.02), rel=1e-3)


def test_a_variant_is_named_beside_the_claim_but_never_the_baseline_it_is_judged_on():
    """NLMPC given the offset-free LESO and a_d beats CFO-MCPCC here; the claim is judged
    against the literal baselines, and the verdict says the variant does better."""
    variant = run("nlmpc", 0.01, label="nlmpc + offset-free LESO + a_d")
    lines = verdict(WIND_PATH, groups(run("cfo-mcpcc", 0.02), run("nlmpc", 0.04), variant))
    assert "**reproduced** — 0.50 × the best baseline (nlmpc, 0.0400 m" in lines[0]
    assert "a labelled variant does better: nlmpc + offset-free LESO + a_d, 0.0100 m" in lines[0]
    table = format_tables([WIND_PATH], [run("cfo-mcpcc", 0.02), run("nlmpc", 0.04), variant])
    row = next(line for line in table.splitlines() if line.startswith("| nlmpc + "))
    assert "| 0.25 |" in row  # its ratio to the best literal baseline, shown, not ranked on
