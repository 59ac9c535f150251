"""synergait.angles: wrap to [-pi, pi), smoothstep, the circular mean, the full turn."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from synergait.angles import TWO_PI, circular_mean, smoothstep, wrap

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


def test_two_pi_is_the_full_turn():
    assert TWO_PI == 2.0 * math.pi


@given(finite)
def test_wrap_lands_in_the_half_open_interval_and_keeps_the_angle(x):
    for w in (wrap(x), float(wrap(np.array([x]))[0])):
        assert -math.pi <= w < math.pi
        turns = (x - w) / TWO_PI  # a whole number of turns apart
        assert abs(turns - round(turns)) < 1e-9 * max(1.0, abs(x))


@given(st.lists(finite, min_size=1, max_size=20))
def test_wrap_of_an_array_equals_wrap_of_each_float(xs):
    assert wrap(np.array(xs)).tolist() == [wrap(x) for x in xs]


def test_wrap_values_and_the_rounding_edge():
    assert wrap(math.pi) == -math.pi
    assert wrap(-math.pi) == -math.pi
    assert wrap(3.0 * math.pi / 2.0) == -math.pi / 2.0
    assert wrap(0.25) == 0.25
    # just below -pi, (x + pi) % 2pi rounds up to the full turn: the plain formula gives +pi
    x = float(np.nextafter(-math.pi, -4.0))
    assert (x + math.pi) % TWO_PI - math.pi == math.pi
    assert wrap(x) == -math.pi
    assert wrap(np.array([x])).tolist() == [-math.pi]
    assert isinstance(wrap(1.0), float)
    assert wrap(np.zeros((2, 3))).shape == (2, 3)


def test_smoothstep_ramp():
    s = np.array([-1.0, 0.0, 0.25, 0.5, 0.75, 1.0, 2.0])
    assert smoothstep(s).tolist() == [0.0, 0.0, 0.15625, 0.5, 0.84375, 1.0, 1.0]
    assert [smoothstep(float(v)) for v in s] == smoothstep(s).tolist()
    grid = np.linspace(0.0, 1.0, 101)
    assert np.all(np.diff(smoothstep(grid)) > 0.0)
    assert np.allclose(smoothstep(1.0 - grid), 1.0 - smoothstep(grid), atol=1e-15, rtol=0)
    h = 1e-6  # zero slope at both ends
    assert smoothstep(h) / h < 1e-5 and (1.0 - smoothstep(1.0 - h)) / h < 1e-5


def test_circular_mean_across_the_cut():
    assert abs(circular_mean([math.pi - 0.1, -math.pi + 0.1]) - math.pi) < 1e-12
    assert np.allclose(circular_mean(np.array([[0.1, 0.3], [0.5, 0.7]]), axis=1), [0.2, 0.6], atol=1e-12, rtol=0)

