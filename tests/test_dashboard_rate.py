"""The dashboard bench's page rate (host.dashboard.bench.update_rate): updates a second while the
robot's stream flows, the pauses between a run's passes (where the cycle index starts over) left
out, every other gap counted however long."""
import math

import pytest

from host.dashboard.bench import update_rate


def test_a_steady_page_at_80_ms_applies_12_5_updates_a_second():
    r = update_rate([[0.08 * i, 10 * i] for i in range(101)])
    assert r["page_updates_per_s"] == pytest.approx(12.5)
    assert r["update_interval_ms"]["median"] == pytest.approx(80.0)
    assert r["pauses_between_passes_s"] == []


def test_the_pause_between_two_passes_is_not_a_missed_update():
    first = [[0.1 * i, 100 + 10 * i] for i in range(30)]
    second = [[5.0 + 0.1 * i, 10 * i] for i in range(30)]        # the next pass: k starts over
    r = update_rate(first + second)
    assert r["page_updates_per_s"] == pytest.approx(10.0)
    assert r["pauses_between_passes_s"] == [pytest.approx(2.1, abs=0.01)]


def test_a_stall_while_the_stream_flows_counts_against_the_rate():
    t = [0.1 * i for i in range(10)] + [0.9 + 2.0 + 0.1 * i for i in range(10)]
    r = update_rate([[x, 10 * i] for i, x in enumerate(t)])       # k goes on: the page fell behind
    assert r["page_updates_per_s"] == pytest.approx(19 / (0.1 * 18 + 2.0))
    assert r["update_interval_ms"]["max"] == pytest.approx(2000.0)
    assert r["pauses_between_passes_s"] == []


def test_no_updates_is_a_rate_of_zero_not_an_error():
    r = update_rate([])
    assert r["page_updates_per_s"] == 0.0 and math.isnan(r["update_interval_ms"]["median"])
