"""The equal-false-alarm interpolation of ``benchmarks/bench_threshold_by_speed.py``."""

from __future__ import annotations

import math

import pytest

from benchmarks import bench_threshold_by_speed


@pytest.fixture(scope="module")
def bench():
    return bench_threshold_by_speed


def test_equal_rate_point_is_exact_for_a_rate_exponential_in_the_scale(bench):
    # rate = 40 exp(-8 s), recall = 1 - s / 2: log-linear interpolation is exact for the
    # rate, and the recall is linear in the scale.
    rows = [
        {"scale": s, "false_alarms_per_km": 40.0 * math.exp(-8.0 * s), "recall": 1.0 - s / 2.0}
        for s in (1.15, 1.0, 0.85, 0.7)
    ]
    target = 40.0 * math.exp(-8.0 * 0.93)
    scale, recall = bench.equal_rate_point(rows, target)
    assert scale == pytest.approx(0.93, abs=1e-12)
    assert recall == pytest.approx(1.0 - 0.93 / 2.0, abs=1e-12)


def test_equal_rate_point_is_none_outside_the_scales_or_with_no_alarms(bench):
    rows = [{"scale": s, "false_alarms_per_km": r, "recall": 0.5} for s, r in ((1.0, 2.0), (0.85, 4.0))]
    assert bench.equal_rate_point(rows, 8.0) is None  # beyond the lowest threshold
    assert bench.equal_rate_point(rows, 1.0) is None  # beyond the highest
    rows[0]["false_alarms_per_km"] = 0.0
    assert bench.equal_rate_point(rows, 3.0) is None  # a pair with a zero rate brackets nothing
