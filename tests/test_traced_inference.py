"""LeakNet's traced inference graph: the eager model's bits, and the eager path whenever it fails."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from leakgym.envs.config import build_config
from leakgym.learned.detector import TorchDetector
from leakgym.learned import traced as traced_module
from leakgym.learned.model import OUTPUT_KEYS
from leakgym.shipped import pretrained_path
from leakgym.config.checks import ConfigError

SIZES = (1, 2, 3, 5, 8, 16, 17, 31, 64, 100)


def shipped(batch_invariant: bool, traced: bool = True) -> TorchDetector:
    """The shipped LeakNet on v1's simulation, scoring through its graph or eagerly."""
    detector = TorchDetector.from_checkpoint(
        pretrained_path("classifier"), params=build_config(version="v1").simulator, batch_invariant=batch_invariant
    )
    detector.traced = traced
    return detector


def windows(n: int, seed: int):
    """Windows with a pulse in some of them, at speeds of both signs (the mirrored input path)."""
    rng = np.random.default_rng(seed)
    forces = 2.0 + 0.05 * rng.standard_normal((n, 128, 2))
    pulse = np.exp(-0.5 * ((np.arange(128) - 64) / 6.0) ** 2)
    forces[::2] += rng.uniform(0.05, 0.5, (forces[::2].shape[0], 1, 2)) * pulse[None, :, None]
    speed = rng.uniform(0.1, 1.3, (n, 1)) * rng.choice([-1.0, 1.0], (n, 1)) + 0.01 * rng.standard_normal((n, 128))
    return forces, speed, rng.uniform(2e5, 6e5, n)


@pytest.mark.parametrize("batch_invariant", [False, True])
def test_the_traced_graph_gives_the_eager_models_bits(batch_invariant):
    traced, eager = shipped(batch_invariant), shipped(batch_invariant, False)
    assert traced.inference_graph() is not None and eager.inference_graph() is None
    for seed, n in enumerate(SIZES):
        a, b = traced.predict(*windows(n, seed)), eager.predict(*windows(n, seed))
        assert set(a) == set(b)
        for key in a:
            assert np.array_equal(a[key], b[key], equal_nan=True), (n, key)


def test_a_failed_trace_falls_back_to_the_eager_model(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no tracing here")

    monkeypatch.setattr(torch.jit, "trace", broken)
    detector = shipped(False)
    assert detector.inference_graph() is None
    out = detector.predict(*windows(3, 0))
    assert np.array_equal(out["score"], shipped(False, False).predict(*windows(3, 0))["score"])


def test_a_graph_that_differs_in_one_bit_is_not_used(monkeypatch):
    real = torch.jit.trace

    def off_by_one_ulp(module, example, **kwargs):
        graph = real(module, example, **kwargs)

        def call(*inputs):
            out = list(graph(*inputs))
            out[OUTPUT_KEYS.index("phi")] = torch.nextafter(out[OUTPUT_KEYS.index("phi")], torch.tensor(10.0))
            return tuple(out)

        return call

    monkeypatch.setattr(torch.jit, "trace", off_by_one_ulp)
    assert traced_module.trace_inference(shipped(False, False).model) is None


def test_traced_must_be_a_bool_and_a_pickled_detector_traces_again():
    with pytest.raises(ConfigError, match=r"TorchDetector\.traced must be true or false, got 'yes'"):
        TorchDetector(shipped(False, False).model, 1.0, 1000.0, traced="yes", mf_inputs=shipped(False, False).mf_inputs)
    detector = shipped(False)
    before = detector.predict(*windows(5, 1))
    copy = pickle.loads(pickle.dumps(detector))
    after = copy.predict(*windows(5, 1))
    assert copy.inference_graph() is not None
    assert all(np.array_equal(before[k], after[k], equal_nan=True) for k in before)


def test_an_environments_detector_spec_can_ask_for_the_eager_model():
    from leakgym.detectors.factory import make_detector

    params = build_config(version="v4").simulator
    eager = make_detector({"kind": "pretrained", "traced": False}, params, batch_invariant=True)
    assert eager.traced is False and eager.inference_graph() is None
    assert make_detector("pretrained", params, batch_invariant=True).inference_graph() is not None
    with pytest.raises(ConfigError, match=r"TorchDetector\.traced must be true or false, got 1"):
        make_detector({"kind": "pretrained", "traced": 1}, params)


def test_a_model_left_in_training_mode_still_scores_as_the_eager_model():
    detector, eager = shipped(False), shipped(False, False)
    detector.model.train()
    out = detector.predict(*windows(4, 2))  # run_model scores in eval mode either way
    assert detector.inference_graph() is None and detector.model.training
    reference = eager.predict(*windows(4, 2))
    assert all(np.array_equal(out[k], reference[k], equal_nan=True) for k in out)
    detector.model.eval()
    assert detector.inference_graph() is not None
