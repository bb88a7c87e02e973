"""labspec.ranges: one rule per quantity, inclusive bounds, every non-finite value
refused, and a reason that names the kind of fault but not the value (so a flood of
different absurd values counts as one kind)."""

import math

import numpy as np
import pytest

from labspec.ranges import RANGES, OutOfRangeError, check, obeys, unit_quaternion


@pytest.mark.parametrize("quantity", sorted(RANGES))
def test_each_rule_takes_its_bounds_and_refuses_beyond_them(quantity):
    r = RANGES[quantity]
    np.testing.assert_array_equal(check(quantity, [r.low, r.high], "t"), [r.low, r.high])
    for bad in (math.nextafter(r.high, math.inf), math.nextafter(r.low, -math.inf)):
        with pytest.raises(OutOfRangeError, match=f"t: {quantity} .* outside"):
            check(quantity, [0.5 * (r.low + r.high), bad], "t")
        assert not obeys(quantity, bad)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(OutOfRangeError) as err:
            check(quantity, bad, "t")
        assert err.value.reason == f"t: {quantity} not finite"


def test_the_reason_is_the_same_for_every_value_of_a_kind():
    reasons = set()
    for value in (1e5, 3.4e38, -7e4):
        with pytest.raises(OutOfRangeError) as err:
            check("position", [0.0, value, 0.0], "VISION_POSITION_ESTIMATE")
        reasons.add(err.value.reason)
        assert f"{value:.3g}" in str(err.value)  # the message shows it; the reason does not
    assert reasons == {"VISION_POSITION_ESTIMATE: position out of range"}


def test_a_quaternion_is_normalised_when_its_norm_is_plausible():
    np.testing.assert_allclose(unit_quaternion([0.0, 0.0, 0.0, 1.2], "q"), [0, 0, 0, 1])
    for bad in ([0.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0], [math.nan, 1.0, 0.0, 0.0]):
        with pytest.raises(OutOfRangeError, match="quaternion norm"):
            unit_quaternion(bad, "q")
