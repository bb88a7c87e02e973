"""PX4's LowPassFilter2p against the Butterworth it implements."""

import math

import numpy as np
import pytest

from groundctl.control.filters import (
    PASS_THROUGH,
    lowpass2p_coefficients,
    lowpass2p_rest,
    lowpass2p_step,
)


def response(coefficients, sample_hz, f):
    """|H| and ∠H of the biquad at ``f`` Hz."""
    b0, b1, b2, a1, a2 = coefficients
    z = np.exp(-2j * math.pi * f / sample_hz)
    return (b0 + b1 * z + b2 * z * z) / (1 + a1 * z + a2 * z * z)


@pytest.mark.parametrize(("sample_hz", "cutoff_hz"), [(250.0, 40.0), (500.0, 20.0), (1000.0, 30.0)])
def test_it_is_a_prewarped_butterworth(sample_hz, cutoff_hz):
    c = lowpass2p_coefficients(sample_hz, cutoff_hz)
    assert abs(response(c, sample_hz, 0.0)) == pytest.approx(1.0)
    assert abs(response(c, sample_hz, cutoff_hz)) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    # the analogue Butterworth at the prewarped frequency: |H|² = 1/(1 + (Ω/Ωc)^4)
    f = cutoff_hz / 3
    warp = math.tan(math.pi * f / sample_hz) / math.tan(math.pi * cutoff_hz / sample_hz)
    assert abs(response(c, sample_hz, f)) == pytest.approx(1 / math.sqrt(1 + warp**4), rel=1e-9)


def test_the_step_is_the_transfer_function_and_rests_where_told():
    c = lowpass2p_coefficients(250.0, 40.0)
    t = np.arange(2000) / 250.0
    x = np.sin(2 * math.pi * 10.0 * t)
    d1 = d2 = 0.0
    y = []
    for v in x:
        out, d1, d2 = lowpass2p_step(v, d1, d2, *c)
        y.append(out)
    tail = slice(1000, None)
    h = response(c, 250.0, 10.0)
    expected = abs(h) * np.sin(2 * math.pi * 10.0 * t + np.angle(h))
    np.testing.assert_allclose(np.array(y)[tail], expected[tail], atol=1e-9)
    rest = lowpass2p_rest(3.0, c[3], c[4])
    assert lowpass2p_step(3.0, rest, rest, *c)[0] == pytest.approx(3.0)


def test_a_cutoff_past_nyquist_passes_through():
    assert lowpass2p_coefficients(250.0, 125.0) == PASS_THROUGH
    assert lowpass2p_coefficients(250.0, 0.0) == PASS_THROUGH
