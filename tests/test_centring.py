"""LeakNet's centring head (ModelParams.centring): the score it adds, its loss on the windows
holding a leak only, and the config that it needs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from leakgym.datasets.generate import generate_dataset
from leakgym.learned.model import LeakNet, ModelParams, run_model
from leakgym.learned.detector import TorchDetector
from leakgym.detectors.protocol import DetectorOutput
from leakgym.learned.model import detection_score, window_score, window_scores
from leakgym.config.checks import ConfigError
from leakgym_agents.detection.config import classifier_config
from leakgym_agents.detection.losses import LossWeights, loss_terms
from leakgym_agents.detection.train import train_classifier

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(channels=(8, 8), kernel_sizes=(9, 5), strides=(4, 2), hidden=16, templates=2, template_taps=9)


NORMALISATION = {
    "force_scale": [1.0, 1.0],
    "speed_scale": [0.05],
    "cond_mean": [0.5, 0.0, 3e5],
    "cond_std": [0.3, 0.01, 1e5],
    "size_mean": [-1.0, -6.0],
    "size_std": [1.0, 0.5],
}


def _model(**extra) -> LeakNet:
    model = LeakNet(64, ModelParams(**SMALL, **extra))
    model.set_normalisation(NORMALISATION)
    return model


def _windows(n: int = 6, w: int = 64):
    rng = np.random.default_rng(4)
    return (
        torch.as_tensor(rng.normal(size=(n, w, 2)), dtype=torch.float32),
        torch.full((n, w), 0.5),
        torch.full((n,), 3e5),
    )


def test_the_score_is_the_detection_score_plus_the_log_probability_of_centred():
    torch.manual_seed(2)
    model = _model(centring=True).eval()
    forces, speed, pressure = _windows()
    with torch.no_grad():
        heads = model(forces, speed, pressure)
    assert set(heads) >= {"logit", "centre"}
    expected = F.softplus(heads["logit"]) + torch.log(torch.sigmoid(heads["centre"]))
    torch.testing.assert_close(window_score(heads), expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(
        run_model(model, forces, speed, pressure)["score"], expected.numpy(), rtol=1e-5, atol=1e-6
    )
    plain = _model().eval()
    with torch.no_grad():
        plain_heads = plain(forces, speed, pressure)
    assert "centre" not in plain_heads and plain.heads.out_features == model.heads.out_features - 1
    torch.testing.assert_close(window_score(plain_heads), detection_score(plain_heads["logit"]), rtol=0, atol=0)


def test_the_centring_loss_is_the_cross_entropy_of_the_windows_holding_a_leak_only():
    torch.manual_seed(3)
    model = _model(centring=True)
    forces, speed, pressure = _windows()
    heads = model(forces, speed, pressure)
    present = torch.tensor([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    centred = torch.tensor([1.0, 0.0, 1.0, 1.0, 0.0, 1.0])
    batch = {
        "leak": present,
        "present": present,
        "phi": torch.full((6,), 0.3),
        "fz": torch.full((6,), 0.5),
        "diameter": torch.full((6,), 2e-3),
        "lag": torch.full((6,), 30.0),
        "centred": centred,
    }
    terms = loss_terms(model, heads, batch, LossWeights(centre=0.5))
    want = F.binary_cross_entropy_with_logits(heads["centre"][:3], centred[:3])
    torch.testing.assert_close(terms["centre"], want)
    others = terms["detection"] + terms["angle"] + 0.2 * terms["size"] + terms["lag"]
    torch.testing.assert_close(terms["total"], others + 0.5 * want)
    # the rows without a leak do not enter it, whatever their target
    batch["centred"] = torch.tensor([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    torch.testing.assert_close(loss_terms(model, heads, batch, LossWeights(centre=0.5))["centre"], want)
    # training.centring_windows: all -> every row, as the batch's centre_rows says
    batch["centre_rows"] = torch.ones(6, dtype=torch.bool)
    every = F.binary_cross_entropy_with_logits(heads["centre"], batch["centred"])
    torch.testing.assert_close(loss_terms(model, heads, batch, LossWeights(centre=0.5))["centre"], every)


def test_the_centring_target_is_a_leak_at_a_centred_lag_on_the_configured_rows():
    from leakgym_agents.detection.labels import with_centred

    batch = {"present": torch.tensor([1.0, 1.0, 0.0, 0.0]), "lag": torch.tensor([60.0, 20.0, 60.0, float("nan")])}
    leak_only = classifier_config(
        ROOT / "configs" / "classifier" / "tiny.yaml", {"training": {"centred_lag_range": [52, 76]}}
    ).training
    out = with_centred(dict(batch), leak_only)
    torch.testing.assert_close(out["centred"], torch.tensor([1.0, 0.0, 0.0, 0.0]))
    assert out["centre_rows"].tolist() == [True, True, False, False]
    every = classifier_config(
        ROOT / "configs" / "classifier" / "tiny.yaml",
        {"training": {"centred_lag_range": [52, 76], "centring_windows": "all"}},
    ).training
    assert with_centred(dict(batch), every)["centre_rows"].tolist() == [True] * 4
    with pytest.raises(ConfigError, match="centring_windows"):
        classifier_config(ROOT / "configs" / "classifier" / "tiny.yaml", {"training": {"centring_windows": "some"}})


def test_training_with_centring_needs_the_centred_lags_and_the_detector_scores_as_trained(tmp_path):
    data = tmp_path / "tiny"
    generate_dataset(ROOT / "configs" / "dataset" / "tiny.yaml", data, seed=0, progress=False)
    tiny = ROOT / "configs" / "classifier" / "tiny.yaml"
    with pytest.raises(ConfigError, match="training.centred_lag_range"):
        train_classifier(classifier_config(tiny, {"model": {"centring": True}}), data, tmp_path / "bad", progress=False)
    with pytest.raises(ConfigError, match="centred_lag_range"):
        classifier_config(tiny, {"training": {"centred_lag_range": [30, 10]}})
    config = classifier_config(
        tiny, {"training": {"epochs": 1, "centred_lag_range": [16, 30]}, "model": {"centring": True}}
    )
    summary = train_classifier(config, data, tmp_path / "run", progress=False)
    assert np.isfinite(summary["best"]["val_centre"])
    detector = TorchDetector.from_checkpoint(tmp_path / "run" / "best.pt")
    forces, speed, pressure = (t.numpy().astype(np.float64) for t in _windows())
    got = detector.score_windows(forces, speed, pressure).score
    np.testing.assert_allclose(got, run_model(detector.model, forces, speed, pressure)["score"], rtol=1e-5, atol=1e-6)


def test_with_centring_use_selection_the_score_stays_the_detection_score_and_the_head_selects():
    torch.manual_seed(2)
    model = _model(centring=True, centring_use="selection").eval()
    forces, speed, pressure = _windows()
    with torch.no_grad():
        heads = model(forces, speed, pressure)
    score, selection = window_scores(heads, "selection")
    torch.testing.assert_close(score, F.softplus(heads["logit"]), rtol=0, atol=0)
    torch.testing.assert_close(
        selection, F.softplus(heads["logit"]) + torch.log(torch.sigmoid(heads["centre"])), rtol=1e-6, atol=1e-6
    )
    both = window_scores(heads, "score")
    torch.testing.assert_close(both[0], both[1], rtol=0, atol=0)
    torch.testing.assert_close(both[0], selection, rtol=0, atol=0)
    out = run_model(model, forces, speed, pressure)
    np.testing.assert_allclose(out["score"], score.numpy(), rtol=1e-6)
    np.testing.assert_allclose(out["selection"], selection.numpy(), rtol=1e-6)
    with pytest.raises(ConfigError, match="centring_use"):
        ModelParams(**SMALL, centring=True, centring_use="both")


def test_the_detector_passes_the_selection_on_and_a_standstill_keeps_only_the_head_term():
    torch.manual_seed(5)
    model = _model(centring=True, centring_use="selection").eval()
    forces, speed, pressure = (t.numpy().astype(np.float64) for t in _windows())
    speed[2, 10] = 0.0  # a stop inside window 2
    # eager: the same path as run_model, so the kept windows compare bit for bit
    detector = TorchDetector(model, threshold=0.1, sample_rate_hz=1000.0, standstill_speed=0.05, forward="eager")
    raw = run_model(model, forces, speed, pressure)
    out = detector.score_windows(forces, speed, pressure)
    assert out.score[2] == 0.0 and np.all(out.score[[0, 1, 3, 4, 5]] == raw["score"][[0, 1, 3, 4, 5]])
    np.testing.assert_allclose(out.selection, out.score + (raw["selection"] - raw["score"]), rtol=0, atol=1e-12)
    assert np.all(out.selection < out.score)  # log sigma(c) < 0
    plain = TorchDetector(_model(centring=True).eval(), threshold=0.1, sample_rate_hz=1000.0)
    assert plain.score_windows(forces, speed, pressure).selection is None  # centring_use: score


def test_events_read_the_estimates_at_the_highest_selection_and_keep_the_highest_score():
    from leakgym_agents.detection.evaluate import events

    calls = {
        "score": np.array([[1.0, 3.0, 2.0], [0.5, 0.2, 0.1]]),
        "phi": np.array([[0.1, 0.2, 0.3], [1.1, 1.2, 1.3]]),
        "lag": np.array([[60.0, 70.0, 80.0], [10.0, 20.0, 30.0]]),
        "selection": np.array([[0.5, 1.0, 1.5], [-3.0, -1.0, -2.0]]),
    }
    ev = events(calls, stride=20)
    assert ev["call"].tolist() == [2, 1] and ev["phi"].tolist() == [0.3, 1.2]
    assert ev["score"].tolist() == [3.0, 0.5] and ev["event_sample"].tolist() == [120.0, 40.0]
    del calls["selection"]
    ev = events(calls, stride=20)
    assert ev["call"].tolist() == [1, 0] and ev["phi"].tolist() == [0.2, 1.1]


class _Recording:
    """conftest's EnergyDetector, recording its outputs; with ``selecting`` its selection
    prefers the earliest window of an alarm (it falls with every call)."""

    def __init__(self, selecting: bool):
        from conftest import EnergyDetector

        self.inner, self.selecting, self.calls = EnergyDetector(), selecting, []
        self.window_samples, self.threshold = self.inner.window_samples, self.inner.threshold

    def score_windows(self, forces, speed, pressure):
        out = self.inner.score_windows(forces, speed, pressure)
        selection = np.full(out.score.shape, -float(len(self.calls))) if self.selecting else None
        self.calls.append((out.score[0], out.phi[0] % (2 * np.pi), len(self.calls)))
        return DetectorOutput(out.score, out.phi, out.size, out.lag, selection=selection)


def test_an_alarm_reports_the_window_with_the_highest_selection():
    from conftest import SMALL

    from leakgym.envs.pipe_inspection import PipeInspectionEnv

    config = dict(SMALL, episode={**SMALL["episode"], "alarm_hold_max_s": 100.0})  # alarms end with the response
    reported = {}
    for selecting in (False, True):
        detector = _Recording(selecting)
        env = PipeInspectionEnv(**config, detector=detector)
        env.reset(seed=4)
        alarms = []
        while True:
            _, _, terminated, truncated, info = env.step(np.array([0.4], dtype=np.float32))
            if info["alarm"]:
                alarms.append(info["alarm_phi"])
            if terminated or truncated:
                break
        # Independent replay: each run of calls at or above the threshold that ended is one alarm.
        runs, run = [], []
        for score, phi, index in detector.calls:
            if score >= detector.threshold:
                run.append((score, phi, index))
            elif run:
                runs.append(run)
                run = []
        assert len(alarms) == len(runs) >= 2
        for phi, run in zip(alarms, runs):
            want = run[0][1] if selecting else max(run, key=lambda c: c[0])[1]
            assert phi == pytest.approx(want, abs=1e-12)
        reported[selecting] = alarms
    assert reported[False] != reported[True]
