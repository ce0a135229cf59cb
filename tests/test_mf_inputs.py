"""LeakNet with the matched filter's outputs as inputs (ModelParams.mf_inputs): the inputs
against the filter itself, the online detector against the training path, old checkpoints."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from leakgym.datasets.config import dataset_config
from leakgym.datasets.generate import generate_dataset, simulate_batch
from leakgym.datasets.storage import load_dataset
from leakgym.detectors.matched_filter import MatchedFilterDetector
from leakgym.learned.model import LeakNet, ModelParams, run_model
from leakgym.learned.detector import TorchDetector
from leakgym.learned.checkpoint import load_model
from leakgym.learned.mf_inputs import MF_FEATURES, N_MF, MatchedFilterInputs
from leakgym.shipped import pretrained_path
from leakgym_agents.detection.config import classifier_config
from leakgym_agents.detection.trace_tensors import TraceTensors
from leakgym_agents.detection.train import train_classifier

ROOT = Path(__file__).resolve().parents[1]
TINY_DATA = ROOT / "configs" / "dataset" / "tiny.yaml"
TINY_MODEL = ROOT / "configs" / "classifier" / "tiny.yaml"
CALIBRATION = 3_000  # leak-free samples per speed bin: enough for a test, far below the default


def draw_windows(leaks: str):
    """200 training windows of the tiny dataset (``leaks`` as in ``simulate_batch``)."""
    config = dataset_config(TINY_DATA)
    params, sampling = config.split_params("train")
    data = simulate_batch(params, sampling, config, 200, np.random.default_rng(5), leaks=leaks)
    w, s = config.window_samples, params.timing.samples_per_control_step
    cut = slice(s, s + w)
    return (
        params,
        w,
        data["forces"][:, cut].astype(np.float64),
        data["speed"][:, cut].astype(np.float64),
        data["pressure"].astype(np.float64),
    )


@pytest.fixture(scope="module")
def windows():
    return draw_windows("drawn")


@pytest.fixture(scope="module")
def leak_windows():
    """A leak in every window: about one in ten is clear enough for the filter to be sure of it."""
    return draw_windows("every")


def test_inputs_are_the_filters_score_and_its_wide_search_estimates(windows):
    params, w, forces, speed, pressure = windows
    inputs = MatchedFilterInputs(params, w, CALIBRATION)
    features = inputs(forces, speed)
    assert features.shape == (forces.shape[0], N_MF) and features.dtype == np.float32
    reference = MatchedFilterDetector(params, window_samples=w, calibration_samples=CALIBRATION)
    out = reference.analyse(forces, speed, pressure)
    np.testing.assert_allclose(features[:, MF_FEATURES.index("score")], out["score"], rtol=1e-5, atol=1e-5)
    # Strong windows without clipped readings take their estimates from the same wide search.
    clipped = reference.bank.clipped(forces.reshape(forces.shape[0], -1))
    free = np.ones(forces.shape[0], bool) if clipped is None else ~clipped.any(axis=1)
    same = out["refined"] & free
    assert same.sum() >= 10
    phi = np.arctan2(features[same, MF_FEATURES.index("sin_phi")], features[same, MF_FEATURES.index("cos_phi")])
    np.testing.assert_allclose(np.angle(np.exp(1j * (phi - out["phi"][same]))), 0.0, atol=1e-5)
    np.testing.assert_allclose(np.exp(features[same, MF_FEATURES.index("log_fz")]), out["size"][same] + 1e-3, rtol=1e-5)
    # The spec rebuilds the same inputs (the detector's online path).
    again = MatchedFilterInputs.from_spec(inputs.spec())
    np.testing.assert_array_equal(again(forces, speed), features)


def test_a_model_without_the_inputs_keeps_its_architecture_and_both_shipped_checkpoints_load(tmp_path):
    import subprocess

    plain = LeakNet(128, ModelParams())
    assert not any(k.startswith("mf_") for k in plain.state_dict())
    assert plain.heads.out_features == 4 + plain.positions
    # The forces-only LeakNet shipped before (now in the git history only) loads unchanged.
    previous = tmp_path / "leaknet-20261214-cnn.pt"
    root = Path(__file__).resolve().parents[1]
    old = subprocess.run(
        ["git", "show", "28ac75f:leakgym/pretrained/leaknet-20261214-cnn.pt"],
        capture_output=True,
        cwd=root,
        check=False,
    )
    if old.returncode != 0:
        pytest.skip("not a git checkout with the history of the shipped models")
    previous.write_bytes(old.stdout)
    model, data = load_model(previous)
    assert not model.params.mf_inputs and model.state_dict().keys() == plain.state_dict().keys()
    assert TorchDetector.from_checkpoint(previous).mf_inputs is None
    # The current one reads the matched filter's inputs.
    current, _ = load_model(pretrained_path("classifier"))
    assert (
        current.params.mf_inputs and TorchDetector.from_checkpoint(pretrained_path("classifier")).mf_inputs is not None
    )
    with_mf = LeakNet(128, ModelParams(mf_inputs=True))
    with pytest.raises(ValueError, match="mf must have shape"):
        with_mf(torch.zeros(2, 128, 2), torch.ones(2, 128), torch.ones(2))


def test_the_gate_starts_at_the_filters_angle(leak_windows):
    """At initialisation (gate 0) a clear leak's angle is about the filter's own."""
    params, w, forces, speed, pressure = leak_windows
    features = MatchedFilterInputs(params, w, CALIBRATION)(forces, speed)
    torch.manual_seed(0)
    model = LeakNet(
        w,
        ModelParams(
            channels=(8, 8),
            kernel_sizes=(9, 5),
            strides=(4, 2),
            hidden=16,
            templates=2,
            template_taps=9,
            mf_inputs=True,
        ),
    ).eval()
    model.set_normalisation(
        {
            "force_scale": [0.2, 0.3],
            "speed_scale": [0.05],
            "cond_mean": [0.6, 0.0, 3.5e5],
            "cond_std": [0.3, 0.01, 1.4e5],
            "size_mean": [-1.0, -6.0],
            "size_std": [1.0, 0.5],
            "mf_mean": features.mean(0).tolist(),
            "mf_std": features.std(0).tolist(),
        }
    )
    strong = np.flatnonzero(features[:, MF_FEATURES.index("log_stat_wide")] > math.log1p(1e3))
    assert strong.size >= 10
    out = run_model(model, forces[strong], speed[strong], pressure[strong], mf=features[strong])
    mf_phi = np.arctan2(features[strong, 4], features[strong, 3])
    assert np.degrees(np.abs(np.angle(np.exp(1j * (out["phi"] - mf_phi))))).max() < 5.0


def test_the_detector_computes_the_inputs_it_was_trained_on(tmp_path):
    data = tmp_path / "tiny"
    generate_dataset(TINY_DATA, data, seed=0, progress=False)
    config = classifier_config(
        TINY_MODEL, {"training": {"epochs": 1}, "model": {"mf_inputs": True, "mf_calibration_samples": CALIBRATION}}
    )
    train_classifier(config, data, tmp_path / "run", progress=False)
    detector = TorchDetector.from_checkpoint(tmp_path / "run" / "best.pt")
    assert detector.mf_inputs is not None and detector.mf_inputs.calibration_samples == CALIBRATION
    split = load_dataset(data).split("test")
    tensors = TraceTensors.from_split(split)
    tensors.attach_matched_filter(
        MatchedFilterInputs(load_dataset(data).config.split_params("train")[0], split.window_samples, CALIBRATION)
    )
    rows, calls = tensors.all_calls(torch.arange(40))
    b = tensors.batch(rows, calls)
    expected = run_model(detector.model, b["forces"], b["speed"], b["pressure"], mf=b["mf"])
    got = detector.predict(
        b["forces"].numpy().astype(np.float64),
        b["speed"].numpy().astype(np.float64),
        b["pressure"].numpy().astype(np.float64),
    )
    for key in ("logit", "phi", "fz", "lag"):
        np.testing.assert_allclose(got[key], expected[key], rtol=1e-4, atol=1e-4)


def test_the_angle_temperature_scales_the_whole_estimate_without_turning_it():
    """ModelParams.angle_temperature: at initialisation (t = 0) the model gives exactly the
    outputs of the same weights without it; a temperature t scales |a| by e^t and keeps phi."""
    torch.manual_seed(1)
    small = dict(
        channels=(8, 8), kernel_sizes=(9, 5), strides=(4, 2), hidden=16, templates=2, template_taps=9, mf_inputs=True
    )
    plain = LeakNet(64, ModelParams(**small)).eval()
    tempered = LeakNet(64, ModelParams(**small, angle_temperature=True)).eval()
    assert tempered.heads.out_features == plain.heads.out_features + 1
    state = tempered.state_dict()
    for key, value in plain.state_dict().items():
        if key.startswith("heads."):
            state[key][:-1] = value  # the temperature is the last output
        else:
            state[key] = value
    tempered.load_state_dict(state)
    rng = np.random.default_rng(3)
    forces = torch.as_tensor(rng.normal(size=(6, 64, 2)), dtype=torch.float32)
    speed, pressure = torch.full((6, 64), 0.5), torch.full((6,), 3e5)
    mf = torch.as_tensor(np.abs(rng.normal(size=(6, N_MF))) + 1.0, dtype=torch.float32)
    with torch.no_grad():
        base = plain(forces, speed, pressure, mf)
        same = tempered(forces, speed, pressure, mf)
        for key in base:
            torch.testing.assert_close(same[key], base[key], rtol=0, atol=0)
        tempered.heads.bias[-1] = 0.7
        hot = tempered(forces, speed, pressure, mf)
    torch.testing.assert_close(hot["angle"], base["angle"] * math.exp(0.7), rtol=1e-5, atol=0)
    torch.testing.assert_close(hot["logit"], base["logit"], rtol=0, atol=0)
