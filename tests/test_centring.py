"""LeakNet's centring head (ModelParams.centring): the score it adds, its loss on the windows
holding a leak only, and the config that it needs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from leakgym.datasets import generate_dataset
from leakgym.learned import LeakNet, ModelParams, TorchDetector, run_model
from leakgym.learned.model import detection_score, window_score
from leakgym.validation import ConfigError
from leakgym_agents.detection.config import classifier_config
from leakgym_agents.detection.losses import LossWeights, loss_terms
from leakgym_agents.detection.train import train_classifier

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(channels=(8, 8), kernel_sizes=(9, 5), strides=(4, 2), hidden=16, templates=2, template_taps=9)


NORMALISATION = {"force_scale": [1.0, 1.0], "speed_scale": [0.05], "cond_mean": [0.5, 0.0, 3e5],
                 "cond_std": [0.3, 0.01, 1e5], "size_mean": [-1.0, -6.0], "size_std": [1.0, 0.5]}


def _model(**extra) -> LeakNet:
    model = LeakNet(64, ModelParams(**SMALL, **extra))
    model.set_normalisation(NORMALISATION)
    return model


def _windows(n: int = 6, w: int = 64):
    rng = np.random.default_rng(4)
    return (torch.as_tensor(rng.normal(size=(n, w, 2)), dtype=torch.float32), torch.full((n, w), 0.5),
            torch.full((n,), 3e5))


def test_the_score_is_the_detection_score_plus_the_log_probability_of_centred():
    torch.manual_seed(2)
    model = _model(centring=True).eval()
    forces, speed, pressure = _windows()
    with torch.no_grad():
        heads = model(forces, speed, pressure)
    assert set(heads) >= {"logit", "centre"}
    expected = F.softplus(heads["logit"]) + torch.log(torch.sigmoid(heads["centre"]))
    torch.testing.assert_close(window_score(heads), expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(run_model(model, forces, speed, pressure)["score"], expected.numpy(), rtol=1e-5,
                               atol=1e-6)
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
    batch = {"leak": present, "present": present, "phi": torch.full((6,), 0.3), "fz": torch.full((6,), 0.5),
             "diameter": torch.full((6,), 2e-3), "lag": torch.full((6,), 30.0), "centred": centred}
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
    from leakgym_agents.detection.train import _with_centred

    batch = {"present": torch.tensor([1.0, 1.0, 0.0, 0.0]), "lag": torch.tensor([60.0, 20.0, 60.0, float("nan")])}
    leak_only = classifier_config(ROOT / "configs" / "classifier" / "tiny.yaml",
                                  {"training": {"centred_lag_range": [52, 76]}}).training
    out = _with_centred(dict(batch), leak_only)
    torch.testing.assert_close(out["centred"], torch.tensor([1.0, 0.0, 0.0, 0.0]))
    assert out["centre_rows"].tolist() == [True, True, False, False]
    every = classifier_config(ROOT / "configs" / "classifier" / "tiny.yaml",
                              {"training": {"centred_lag_range": [52, 76], "centring_windows": "all"}}).training
    assert _with_centred(dict(batch), every)["centre_rows"].tolist() == [True] * 4
    with pytest.raises(ConfigError, match="centring_windows"):
        classifier_config(ROOT / "configs" / "classifier" / "tiny.yaml", {"training": {"centring_windows": "some"}})


def test_training_with_centring_needs_the_centred_lags_and_the_detector_scores_as_trained(tmp_path):
    data = tmp_path / "tiny"
    generate_dataset(ROOT / "configs" / "dataset" / "tiny.yaml", data, seed=0, progress=False)
    tiny = ROOT / "configs" / "classifier" / "tiny.yaml"
    with pytest.raises(ConfigError, match="training.centred_lag_range"):
        train_classifier(classifier_config(tiny, {"model": {"centring": True}}), data, tmp_path / "bad",
                         progress=False)
    with pytest.raises(ConfigError, match="centred_lag_range"):
        classifier_config(tiny, {"training": {"centred_lag_range": [30, 10]}})
    config = classifier_config(tiny, {"training": {"epochs": 1, "centred_lag_range": [16, 30]},
                                      "model": {"centring": True}})
    summary = train_classifier(config, data, tmp_path / "run", progress=False)
    assert np.isfinite(summary["best"]["val_centre"])
    detector = TorchDetector.from_checkpoint(tmp_path / "run" / "best.pt")
    forces, speed, pressure = (t.numpy().astype(np.float64) for t in _windows())
    got = detector.score_windows(forces, speed, pressure).score
    np.testing.assert_allclose(got, run_model(detector.model, forces, speed, pressure)["score"], rtol=1e-5, atol=1e-6)
