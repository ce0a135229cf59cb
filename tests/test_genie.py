"""The genie-aided detection bound: the clairvoyant test against analytic references (white and
AR(1) noise with its exact dense covariance), the noise-free replays of a stored dataset, and
the evaluation's genie block."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
from leakgym_agents.detection.genie import GenieOptions, genie_metrics, genie_statistics, speed_bin_index

from leakgym.angles import angle_error
from leakgym.config.checks import ConfigError
from leakgym.config.files import load_yaml
from leakgym.datasets.config import dataset_config
from leakgym.datasets.generate import generate_dataset, simulate_task, split_tasks
from leakgym.datasets.replay import leak_responses, noise_free, noise_traces
from leakgym.datasets.storage import DatasetError, load_dataset
from leakgym.detectors.genie import Whitener, colour_blind_lrt, fit_whitener, gaussian_auc, gaussian_recall, lrt, whiten

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "dataset" / "tiny.yaml"


def _pulse(length: int, start: int) -> np.ndarray:
    """A two-channel leak-like response, zero before ``start``."""
    t = np.arange(length) - start
    env = np.where(t >= 0, np.exp(-np.maximum(t, 0) / 12.0) * np.sin(0.3 * np.maximum(t, 0)), 0.0)
    return np.stack([env, -0.6 * env], axis=1)


def test_white_noise_auc_is_phi_of_d_over_root_2():
    rng = np.random.default_rng(0)
    length, sigma, n = 80, 0.5, 6000
    s = 0.9 * _pulse(length, 10)
    d_exact = math.sqrt(np.sum(s**2)) / sigma
    whitener = fit_whitener(rng.normal(0.0, sigma, (400, length, 2)), order=0)
    neg = rng.normal(0.0, sigma, (n, length, 2))
    pos = s + rng.normal(0.0, sigma, (n, length, 2))
    z_neg, _ = lrt(np.broadcast_to(s, neg.shape), neg, whitener)
    z_pos, d_pos = lrt(np.broadcast_to(s, pos.shape), pos, whitener)
    assert d_pos == pytest.approx(np.full(n, d_exact), rel=0.03)
    # The Mann-Whitney AUC of the two samples against the closed form (MC std about 0.004).
    auc = scipy.stats.mannwhitneyu(z_pos, z_neg).statistic / (n * n)
    assert auc == pytest.approx(scipy.stats.norm.cdf(d_exact / math.sqrt(2.0)), abs=0.015)
    assert gaussian_auc(d_pos) == pytest.approx(scipy.stats.norm.cdf(d_exact / math.sqrt(2.0)), abs=0.01)
    assert np.mean(z_neg) == pytest.approx(0.0, abs=0.05) and np.std(z_neg) == pytest.approx(1.0, abs=0.05)
    for alpha in (0.1, 0.01):
        expected = scipy.stats.norm.sf(scipy.stats.norm.isf(alpha) - d_exact)
        assert gaussian_recall(np.full(3, d_exact), alpha) == pytest.approx(expected, rel=1e-9)
        measured = np.mean(z_pos >= np.quantile(z_neg, 1.0 - alpha))
        assert measured == pytest.approx(expected, abs=0.03)


def _ar1_cov(length: int, phi: float, sigma: float) -> np.ndarray:
    lags = np.abs(np.arange(length)[:, None] - np.arange(length)[None, :])
    return sigma**2 / (1.0 - phi**2) * phi**lags


def test_ar1_whitening_equals_the_dense_covariance_inverse():
    length, phi, sigma = 60, 0.8, 0.2
    rng = np.random.default_rng(1)
    s = _pulse(length, 5)  # zero over the first (order) samples: the conditioning does not matter
    x = rng.normal(size=(4, length, 2))
    exact = Whitener(np.array([[[phi, 0.0], [0.0, phi]]]), sigma**2 * np.eye(2), np.zeros(2), 0)
    z, d = lrt(np.broadcast_to(s, x.shape), x, exact)
    cov = _ar1_cov(length, phi, sigma)  # channels independent: Sigma is block-diagonal
    quad = sum(s[:, c] @ np.linalg.solve(cov, s[:, c]) for c in range(2))
    cross = np.array([sum(s[:, c] @ np.linalg.solve(cov, xi[:, c]) for c in range(2)) for xi in x])
    assert d == pytest.approx(np.full(4, math.sqrt(quad)), rel=1e-10)
    assert z * d == pytest.approx(cross, rel=1e-10)


def test_colour_blind_filter_against_the_dense_covariance():
    length, phi, sigma = 60, 0.8, 0.2
    rng = np.random.default_rng(3)
    e = rng.normal(size=(3000, length + 40, 2)) * sigma
    noise = np.zeros_like(e)
    for t in range(1, e.shape[1]):
        noise[:, t] = phi * noise[:, t - 1] + e[:, t]
    noise = noise[:, 40:]
    s = _pulse(length, 5)
    cov = _ar1_cov(length, phi, sigma)
    energy = np.sum(s**2)
    spread = math.sqrt(sum(s[:, c] @ cov @ s[:, c] for c in range(2)))
    whitened = math.sqrt(sum(s[:, c] @ np.linalg.solve(cov, s[:, c]) for c in range(2)))
    z, d = colour_blind_lrt(s[None], s[None] + noise[:1], noise)
    assert d[0] == pytest.approx(energy / spread, rel=0.05)
    assert d[0] < whitened  # Cauchy-Schwarz: ignoring the colour costs deflection
    assert z[0] == pytest.approx((energy + np.sum(s * noise[0])) / spread, rel=0.05)


def test_fit_recovers_an_ar_process_and_whitens_it():
    rng = np.random.default_rng(2)
    n, length, phi, sigma = 300, 200, np.array([0.9, 0.5]), np.array([0.1, 0.3])
    e = rng.normal(size=(n, length + 50, 2)) * sigma
    x = np.zeros_like(e)
    for t in range(1, x.shape[1]):
        x[:, t] = phi * x[:, t - 1] + e[:, t]
    x = x[:, 50:] + np.array([0.02, -0.01])  # a stationary start and a mean
    w = fit_whitener(x, order=3)
    assert np.diag(w.coefficients[0]) == pytest.approx(phi, abs=0.01)
    assert np.abs(w.coefficients[1:]).max() < 0.02
    assert np.sqrt(np.diag(w.innovation_cov)) == pytest.approx(sigma, rel=0.02)
    u = whiten(x, w)
    assert u.std(axis=(0, 1)) == pytest.approx([1.0, 1.0], abs=0.02)
    assert abs(np.mean(u[:, 1:, 0] * u[:, :-1, 0])) < 0.02


def test_bad_input_names_the_field():
    with pytest.raises(ConfigError, match="order"):
        fit_whitener(np.zeros((3, 10, 2)), order=9)
    with pytest.raises(ConfigError, match="shape"):
        fit_whitener(np.zeros((3, 10)), order=1)
    with pytest.raises(ConfigError, match="false_positive_rate"):
        gaussian_recall(np.ones(2), 0.0)
    with pytest.raises(ConfigError, match="noise_traces"):
        GenieOptions(noise_traces=2)


def test_speed_bins_clip_to_the_ends():
    edges = np.array([0.3, 0.5, 0.7])
    assert speed_bin_index(np.array([0.1, 0.3, 0.49, 0.5, -0.6, 0.7, 2.0]), edges).tolist() == [0, 0, 0, 1, 1, 1, 1]


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    data = load_yaml(TINY)
    data["splits"] = {name: data["splits"][name] for name in ("test", "policy")}
    data["splits"]["test"] = 256
    data["splits"]["policy"]["traces"] = 160
    data["batch_size"] = 128
    out = tmp_path_factory.mktemp("genie") / "data"
    generate_dataset(dataset_config(data), out, seed=5, progress=False)
    return load_dataset(out)


def test_replay_gives_back_the_stored_traces_and_their_leak_responses(tiny_dataset):
    ds = tiny_dataset
    config, seed = ds.config, ds.manifest["seed"]
    for name in ("test", "policy"):
        split = ds.split(name)
        task = split_tasks(config, seed, name)[1]
        again = simulate_task(*task)  # the second batch, with its noise: the stored bytes
        assert np.array_equal(again["forces"], split["forces"][128 : 128 + task[3]])
        for block in leak_responses(config, seed, name, stop=1):
            rows = block["rows"]
            assert rows.tolist() == list(range(128))  # stop=1: the first batch only
            assert np.array_equal(block["kind"], split["kind"][rows])
            assert np.array_equal(block["event_sample"], split["event_sample"][rows])
            leak = np.asarray(split["leak"][rows])
            # Every trace has a leak response (the drawn leak, or the one its row drew) ...
            energy = np.sum(block["response"] ** 2, axis=(1, 2))
            assert np.all(energy[leak] > 0)
            # ... passing where the stored label puts the leak.
            assert np.array_equal(block["passing_sample"][leak], split["event_sample"][rows][leak])
            residual = np.asarray(split["forces"][rows], dtype=np.float64) - block["quiet"]
            # Without the leak, what is left of a leak-free trace is its noise (white plus pipe, ~0.1 N).
            assert 0.01 < residual[~leak].std() < 0.5
            # With it, the residual holds the response: it shrinks once s is taken out.
            big = leak & (energy > 100 * residual[~leak].var() * residual.shape[1])
            assert big.any()
            assert np.all(np.sum((residual[big] - block["response"][big]) ** 2, axis=(1, 2)) < energy[big])


def test_noise_free_params_switch_off_noise_only():
    params = dataset_config(TINY).split_params("test")[0]
    quiet = noise_free(params)
    assert not (quiet.noise.sensor_white or quiet.noise.roughness or quiet.noise.vibration or quiet.noise.drift)
    assert quiet.sensor.adc_lsb == 0.0 and quiet.sensor.preload == params.sensor.preload
    assert quiet.drum == params.drum and quiet.scenario == params.scenario


def test_noise_traces_are_leak_free_and_of_their_own_stream(tiny_dataset):
    config = tiny_dataset.config
    a = noise_traces(config, "test", (0.5, 0.7), 20, seed=3, stream=0)
    b = noise_traces(config, "test", (0.5, 0.7), 20, seed=3, stream=1)
    assert a.shape == (20, config.trace_samples("test"), 2)
    assert np.array_equal(a, noise_traces(config, "test", (0.5, 0.7), 20, seed=3, stream=0))
    assert not np.array_equal(a, b)
    assert abs(a.mean()) < 0.05


def test_genie_block_beside_the_detectors(tiny_dataset):
    ds = tiny_dataset
    split = ds.split("test")
    options = GenieOptions(noise_traces=64, speed_bins=2, order=8)
    stats = genie_statistics(ds, "test", np.arange(200), options)
    leak = np.asarray(split["leak"][:200])
    assert np.all(stats["d"][leak] > 0)
    # Leak-free traces: z is about N(0, 1) under the noise model.
    assert abs(np.mean(stats["z"][~leak])) < 0.4 and 0.6 < np.std(stats["z"][~leak]) < 1.6
    rng = np.random.default_rng(0)
    oracle = np.where(leak, 1.0, 0.0) + 0.01 * rng.normal(size=200)  # a perfect detector
    coin = rng.uniform(size=200)
    m = genie_metrics(
        split,
        stats,
        {"oracle": (oracle, 0.5), "coin": (coin, 0.9)},
        (0.5, 1.0, 2.0, 8.0),
        (1.0, 3.0, 6.0),
        (0.3, 0.7, 1.1),
    )
    assert m["traces"] == 200 and m["leaks"] == int(leak.sum())
    assert m["detectors"]["oracle"]["roc_auc"] == 1.0 and m["detectors"]["oracle"]["recall"] == 1.0
    assert m["operating_points"]["coin"]["false_positive_rate"] == pytest.approx(np.mean(coin[~leak] >= 0.9))
    # The genie at the coin's 10 % false-alarm rate beats the coin.
    assert m["detectors"]["coin"]["genie_recall"] > m["detectors"]["coin"]["recall"]
    assert m["roc_auc"] > 0.8 and 0.0 <= m["gaussian_roc_auc"] <= 1.0
    # The pipe noise is coloured: whitening against it raises the deflection over a white model's.
    assert m["median_colour_gain"] > 1.0 and 0.5 <= m["white_roc_auc"] <= 1.0
    rates = m["detection_rate_at_false_positive_rate"]
    assert rates["0.1"]["detection_rate"] >= rates["0.01"]["detection_rate"] >= rates["0.001"]["detection_rate"]
    assert rates["0.1"]["gaussian"] == pytest.approx(gaussian_recall(stats["d"][leak], 0.1))
    assert sum(b["leaks"] for b in m["by_diameter_mm"]) == int(leak.sum())
    assert [c["diameter_mm"] for c in m["by_diameter_speed"]] == [[0.5, 1.0], [1.0, 2.0], [2.0, 8.0]]
    assert sum(b["leaks"] for b in m["by_profile"].values()) == int(leak.sum())
    cells = sum(b["leaks"] for c in m["by_diameter_speed"] for b in c["by_speed_m_s"])
    assert cells == int(leak.sum())


def test_a_dataset_that_does_not_replay_is_refused(tiny_dataset, tmp_path):
    ds = tiny_dataset
    ds.manifest["seed"] = ds.manifest["seed"] + 1  # another seed draws other traces
    try:
        with pytest.raises(DatasetError, match="cannot be replayed"):
            genie_statistics(ds, "test", np.arange(10), GenieOptions(noise_traces=8, speed_bins=1, order=2))
    finally:
        ds.manifest["seed"] = ds.manifest["seed"] - 1


def test_metrics_stay_defined_without_negatives_or_with_every_negative_flagged(tiny_dataset):
    split = tiny_dataset.split("test")
    n = 40
    leak = np.asarray(split["leak"][:n])
    stats = {
        "z": np.where(leak, 3.0, 0.0),
        "d": np.where(leak, 3.0, 0.0),
        "z_white": np.zeros(n),
        "d_white": np.ones(n),
        "passing_speed": np.full(n, 0.5),
        "noise_model": {},
    }
    edges = ((0.5, 3.0), (2.0, 6.0), (0.3, 1.1))
    m = genie_metrics(split, stats, {"all": (np.ones(n), 0.5)}, *edges)  # flags every negative
    assert m["operating_points"]["all"]["false_positive_rate"] == 1.0
    assert 0.0 < m["detectors"]["all"]["gaussian_recall"] <= 1.0
    only_leaks = {key: (v[leak] if isinstance(v, np.ndarray) else v) for key, v in stats.items()}

    class Leaks:
        def __getitem__(self, field):
            return np.asarray(split[field][:n])[leak]

    m = genie_metrics(Leaks(), only_leaks, {"all": (np.ones(int(leak.sum())), 0.5)}, *edges)
    assert math.isnan(m["roc_auc"]) and math.isnan(m["detectors"]["all"]["gaussian_recall"])


def test_estimates_against_the_pipe_noise_bound_and_recrossed_leaks(tiny_dataset):
    ds = tiny_dataset
    split = ds.split("test")
    n = 200
    stats = genie_statistics(ds, "test", np.arange(n), GenieOptions(noise_traces=64, speed_bins=2, order=8))
    leak = np.asarray(split["leak"][:n])
    bound = stats["phi_bound_deg"]
    assert np.all(np.isfinite(bound[leak]) & (bound[leak] > 0))
    assert np.all(stats["phi_bound_known_position_deg"][leak] <= bound[leak] * (1 + 1e-9))
    diameter = np.asarray(split["diameter"][:n], dtype=np.float64) * 1e3
    small, large = leak & (diameter < 1.0), leak & (diameter >= 2.0)
    assert np.median(bound[small]) > 3 * np.median(bound[large])  # a bigger leak is easier to read
    assert np.median(stats["fz_bound_rel"][large]) < np.median(stats["fz_bound_rel"][small])
    assert np.all(stats["crossings"][leak] == 1)  # constant speeds and short traces: every leak passed once
    # Estimators that err by k times the bound (k = 0, 1, 2), in every quantity.
    rng = np.random.default_rng(4)
    phi = np.asarray(split["phi"][:n], dtype=np.float64)
    fz = np.asarray(split["fz_peak"][:n], dtype=np.float64)
    d_m = np.asarray(split["diameter"][:n], dtype=np.float64)
    u = rng.choice([-1.0, 1.0], size=(3, n))  # +-1: each cell's RMSE is exactly its bound's RMS
    estimates = {
        f"x{k}": {
            "phi": phi + k * np.radians(bound) * u[0],
            "size": fz * np.exp(k * stats["fz_bound_rel"] * u[1]),
            "diameter": d_m * np.exp(k * stats["diameter_bound_rel"] * u[2]),
        }
        for k in (0, 1, 2)
    }
    scores = {name: (np.where(leak, 1.0, 0.0), 0.5) for name in estimates}
    edges = ((0.5, 1.0, 2.0, 8.0), (1.0, 3.0, 6.0), (0.3, 0.7, 1.1))
    stats["crossings"] = np.where(np.arange(n) % 3 == 0, 2, 1)  # mark a third of the traces recrossed
    m = genie_metrics(split, stats, scores, *edges, estimates=estimates)
    est = m["estimation"]
    assert est["leaks"] == int(leak.sum())
    for k in (0, 1, 2):
        d = est["detectors"][f"x{k}"]
        assert d["fz_ratio"] == pytest.approx(k, abs=1e-6) and d["diameter_ratio"] == pytest.approx(k, abs=1e-6)
        for cell in est["by_phi_bound_deg"][f"x{k}"]:
            if cell["n"] and cell["bound_deg"][1] <= 20.0:  # errors small enough not to wrap
                assert cell["rmse_deg"] == pytest.approx(k * cell["bound_rmse_deg"], rel=1e-6)
    cells = [c for row in est["by_diameter_speed"] for c in row["by_speed_m_s"]]
    assert sum(c["leaks"] for c in cells) == int(leak.sum())
    judged = [c for c in cells if c["leaks"] >= 10 and 0.5 <= c["phi_bound_rms_deg"] <= 5.0]
    verdict = est["phi_verdict"]
    assert len(verdict["cells"]) == len(judged)
    assert verdict["detectors"]["x0"]["met"] is (True if judged else None)
    if judged:
        assert verdict["detectors"]["x1"]["met"] and not verdict["detectors"]["x2"]["met"]
        assert verdict["detectors"]["x2"]["worst_ratio"] == pytest.approx(2.0, rel=1e-6)
    twice = (np.arange(n) % 3 == 0) & leak
    assert m["recrossed"]["leaks"] == int(twice.sum()) and m["crossed_once"]["leaks"] == int((leak & ~twice).sum())
    assert m["recrossed"]["detectors"]["x0"]["phi_mae_deg"] == 0.0
    assert m["recrossed"]["detectors"]["x1"]["phi_mae_deg"] == pytest.approx(
        np.mean(np.degrees(angle_error(np.radians(bound[twice]), 0.0)))
    )
    # Without estimates (or bounds) there is no estimation block.
    assert "estimation" not in genie_metrics(split, stats, scores, *edges)
