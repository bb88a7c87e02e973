"""The bounded re-tune: one rule for every controller, and it picks what it measured."""

from __future__ import annotations

import math

import pytest

from groundctl.bench.tuning import tune
from groundctl.control.registry import CONTROLLERS, make_config, scaled_overrides
from groundctl.control.types import ConfigError


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_scale_one_is_the_published_setting(name):
    assert make_config(name, scaled_overrides(name, 1.0, 1.0)) == make_config(name)


def test_rates_scale_by_the_factor_and_products_of_rates_by_its_powers():
    cfo = scaled_overrides("cfo-mcpcc", 2.0, 0.5)
    assert cfo["k_v"] == [12.0] * 3 and cfo["observer_omega"] == [1.5] * 3
    ladrc = scaled_overrides("ladrc", 2.0, 0.5)
    assert ladrc["k_a1"] == pytest.approx(0.6) and ladrc["eso_betas"] == [7.0, 12.25]
    nladrc = scaled_overrides("nladrc", 2.0, 0.5)
    assert nladrc["h_nlsef"] == 12.5 and nladrc["beta03"] == pytest.approx(2000 / 8)
    with pytest.raises(ConfigError):
        scaled_overrides("lqr", 1.0, 1.0)


def test_the_search_keeps_the_lowest_rmse_that_kept_control():
    result = tune("px4-pid", scales=(0.5, 1.0), truncate=12.0)
    assert len(result.grid) == 2  # no observer: a search over the feedback scale alone
    flown = [g for g in result.grid if not g["lost_control"]]
    best = min(flown, key=lambda g: g["rmse_m"])
    assert result.feedback_scale == best["feedback_scale"]
    assert math.isclose(result.rmse_m, best["rmse_m"])
    assert result.overrides == scaled_overrides("px4-pid", result.feedback_scale, 1.0)
