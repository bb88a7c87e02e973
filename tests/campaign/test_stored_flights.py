"""The lockstep path flies the flights it flew before it was made fast: a handful of
campaign rows and preflight draws, their factors, seeds and results stored by
``tests/fixtures/stored_flights.py`` (at the commit it names), flown again here."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from groundctl.bench.campaign.spec import FACTORS
from tests.fixtures import stored_flights

STORED = json.loads((Path(__file__).parents[1] / "fixtures" / "stored_flights.json").read_text())
RELATIVE = 1e-6
"""Float tolerance of every result: the same arithmetic, regrouped into compiled loops."""


def _same(flown: dict[str, Any], stored: dict[str, Any]) -> None:
    assert flown.keys() == stored.keys()
    for key, want in stored.items():
        got = flown[key]
        if isinstance(got, float) and math.isnan(got):
            got = None
        if isinstance(want, float) and isinstance(got, float):
            assert got == pytest.approx(want, rel=RELATIVE, abs=1e-12), key
        else:
            assert got == want, key


@pytest.mark.parametrize(
    "stored",
    STORED["campaign"],
    ids=[
        f"{f['row']['controller']}-{f['row']['gains']}-{f['row']['scenario']}"
        for f in STORED["campaign"]
    ],
)
def test_a_stored_campaign_flight_flies_the_same(stored: dict[str, Any]) -> None:
    _same(stored_flights.fly_campaign_row(stored["row"]), stored["result"])


@pytest.mark.parametrize("stored", STORED["preflight"], ids=lambda f: f["controller"])
def test_a_stored_preflight_flight_flies_the_same(stored: dict[str, Any]) -> None:
    _same(stored_flights.fly_preflight_draw(stored["controller"], stored["draw"]),
          stored["result"])  # fmt: skip


def test_the_stored_rows_are_still_the_campaigns() -> None:
    """The rows are the campaign file's own (same factors, same seeds, the same flight
    identities; factors added since are at their defaults) — the comparison is of
    flights, not of a file that drifted."""
    for stored, row in zip(STORED["campaign"], stored_flights.campaign_rows(), strict=True):
        assert {k: row[k] for k in stored["row"]} == stored["row"]
        assert {k: row[k] for k in row.keys() - stored["row"].keys()} == {
            name: FACTORS[name].default for name in row.keys() - stored["row"].keys()
        }
    assert [(f["controller"], f["draw"]) for f in STORED["preflight"]] == [
        (name, draw) for name, draw in stored_flights.preflight_draws()
    ]
