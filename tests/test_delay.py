"""The actuation delay line (host/loop/delay.py), the one every loop and log reader applies: u_k
comes out d periods later, 0 before the first command, the values moved, never computed."""
from __future__ import annotations

import numpy as np
import pytest

from host.loop.delay import DelayLine, delayed


@pytest.mark.parametrize("d", [0, 1, 3])
def test_a_command_comes_out_d_periods_later_and_zero_before_the_first(d):
    rng = np.random.default_rng(d)
    u = rng.normal(size=(20, 2))
    line = DelayLine(d, 2)
    out = np.array([line.push(row) for row in u])
    assert np.array_equal(out[:d], np.zeros((d, 2)))
    assert np.array_equal(out[d:], u[:20 - d])          # bit for bit: moved, not computed


@pytest.mark.parametrize("d", [0, 2, 25])
def test_a_whole_run_delayed_at_once_equals_the_period_by_period_line(d):
    u = np.random.default_rng(7).normal(size=(20, 3))
    line = DelayLine(d, 3)
    assert np.array_equal(delayed(u, d), np.array([line.push(row) for row in u]))
    assert np.array_equal(delayed(u[:, 0], d), delayed(u, d)[:, 0])   # one joint as a flat array


def test_a_negative_delay_is_refused_naming_the_range():
    with pytest.raises(ValueError, match="0 or more"):
        DelayLine(-1, 2)
    with pytest.raises(ValueError, match="0 or more"):
        delayed(np.zeros(3), -1)
