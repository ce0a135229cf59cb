"""The passing-speed bookkeeping and figure of ``benchmarks/bench_detector_speed_robustness.py``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import bench_detector_speed_robustness


@pytest.fixture(scope="module")
def bench():
    return bench_detector_speed_robustness


def test_recall_by_speed_counts_each_bin_and_skips_leaks_never_passed(bench):
    speed = np.array([0.05, 0.15, 0.17, 0.55, np.nan, 1.9])
    found = np.array([True, False, True, True, True, False])
    counts, recall = bench.recall_by_speed(speed, found, bins=14)
    want = np.zeros(14, dtype=int)
    want[[0, 1, 5, 13]] = [1, 2, 1, 1]  # 1.9 m/s clips into the last bin; NaN is left out
    np.testing.assert_array_equal(counts, want)
    assert recall[0] == 1.0 and recall[1] == 0.5 and recall[5] == 1.0 and recall[13] == 0.0
    assert np.isnan(recall[2]) and np.isnan(recall[12])


def test_speed_matched_recall_interpolates_the_reference_and_counts_unpassed_leaks_as_missed(bench):
    reference = np.full(14, np.nan)
    reference[[1, 5]] = [0.8, 0.4]  # centres 0.15 and 0.55 m/s
    # 0.35 m/s is half-way: 0.6; a leak never passed is a miss.
    assert bench.speed_matched_recall(np.array([0.35, 0.15, np.nan]), reference) == pytest.approx((0.6 + 0.8) / 3)
    # outside the visited bins the ends hold
    assert bench.speed_matched_recall(np.array([0.01, 1.3]), reference) == pytest.approx(0.6)


def test_perturbed_accelerate_swings_the_command_by_0_3_each_second(bench):
    class Fixed:
        def predict(self, obs, episode_start=None, deterministic=True):
            return np.full((len(obs), 1), 0.5, dtype=np.float32), None

    policy = bench.Perturbed(Fixed(), "accelerate", seed=0, control_period_s=0.02)
    actions = np.concatenate([policy.predict(np.zeros((3, 4)))[0] for _ in range(200)], axis=1).astype(np.float64)
    np.testing.assert_allclose(np.unique(actions), [0.2, 0.8], atol=1e-6)
    # each robot holds each level for 50 control steps (1 s) at a time, with its own phase
    for row in actions:
        edges = np.flatnonzero(np.diff(row) != 0)
        assert edges.size >= 3 and np.all(np.diff(edges) == 50)
    assert len({int(np.flatnonzero(np.diff(row) != 0)[0]) for row in actions}) > 1  # phases differ
    with pytest.raises(ValueError, match="unknown"):
        bench.Perturbed(Fixed(), "wobble")


def test_plot_draws_a_png_from_the_json_the_benchmark_writes(bench, tmp_path):
    passes = {"bin_m_s": 0.1, "leaks": [0, 3, 0, 0, 0, 9, 0, 0, 0, 1, 0, 0, 0, 0], "recall": [float("nan")] * 14}
    out = {
        "env_version": "v1",
        "sections": 2,
        "seed": 1000,
        "reference": {"pretrained": {"bin_m_s": 0.1, "recall": [float("nan"), 0.8] + [float("nan")] * 12}},
        "results": {
            "pretrained": {
                "heuristic": {
                    "none": {"recall": 0.5, "passes_by_speed": passes},
                    "accelerate": {"recall": 0.4, "passes_by_speed": passes},
                }
            }
        },
    }
    saved = tmp_path / "run.json"
    saved.write_text(json.dumps(out))
    png = tmp_path / "f.png"
    assert bench.main(["--replot", str(saved), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
