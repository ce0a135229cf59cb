"""LeakNet's compiled pass: the eager model's outputs to float rounding, and each window's bits in any batch."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from leakgym.config.checks import ConfigError
from leakgym.learned.checkpoint import load_model
from leakgym.learned.compiled import PARALLEL_MIN_ROWS, CompiledLeakNet
from leakgym.learned.mf_inputs import N_MF
from leakgym.learned.model import OUTPUT_KEYS, LeakNet, ModelParams, run_model, window_scores
from leakgym.shipped import pretrained_path

# |compiled - eager| <= ATOL + RTOL |eager|: the eager model computes in float32 (its rounding
# of a window's sums is a few 1e-7 relative), the compiled pass in float64.
ATOL, RTOL = 1e-5, 1e-5
# Against the eager model run in float64 on the same float32 inputs only the order of the sums differs.
TIGHT = 1e-9


def eager_float64(model: LeakNet, forces, speed, pressure, mf) -> dict:
    """``run_model``'s outputs from a float64 copy of ``model`` (inputs rounded to float32 first)."""
    twin = copy.deepcopy(model).double().eval()

    def tensor(x):
        return torch.as_tensor(np.asarray(x, dtype=np.float32), dtype=torch.float64)

    with torch.no_grad():
        heads = twin(tensor(forces), tensor(speed), tensor(pressure), None if mf is None else tensor(mf))
        decoded = twin.decode(heads)
        decoded["score"], decoded["selection"] = window_scores(heads, twin.params.centring_use)
    return {key: decoded[key].numpy() for key in OUTPUT_KEYS}


def windows(n: int, seed: int, mf: bool):
    """Windows with a pulse in half of them, at speeds of both signs, some outside the
    templates' speed range and the training speeds (the clamps), with matched-filter inputs."""
    rng = np.random.default_rng(seed)
    forces = 2.0 + 0.05 * rng.standard_normal((n, 128, 2))
    pulse = np.exp(-0.5 * ((np.arange(128) - rng.integers(20, 108, (n, 1))) / 6.0) ** 2)
    forces[::2] += rng.uniform(0.05, 0.5, (forces[::2].shape[0], 1, 2)) * pulse[::2, :, None]
    level = rng.choice([0.05, 0.3, 0.8, 1.3, 2.5], (n, 1)) * rng.choice([-1.0, 1.0], (n, 1))
    speed = level + 0.01 * rng.standard_normal((n, 128))
    pressure = rng.uniform(2e5, 6e5, n)
    if not mf:
        return forces, speed, pressure, None
    inputs = np.zeros((n, N_MF), dtype=np.float32)
    inputs[:, :3] = rng.uniform(0.0, 8.0, (n, 3))
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    inputs[:, 3], inputs[:, 4] = np.cos(phi), np.sin(phi)
    inputs[:, 5], inputs[:, 6] = rng.normal(0.0, 1.0, n), rng.uniform(0.0, 1.0, n)
    return forces, speed, pressure, inputs


def assert_close(got: dict, expected: dict, label, atol: float = ATOL, rtol: float = RTOL) -> None:
    """Every output within ``atol + rtol |expected|``; ``phi`` as the angle vector
    ``phi_concentration (cos phi, sin phi)`` (a faint window's direction is loose)."""
    assert list(got) == list(OUTPUT_KEYS)
    for key in OUTPUT_KEYS:
        a, b = got[key], expected[key]
        assert a.dtype == np.float64 and a.shape == b.shape, (label, key)
        if key == "phi":
            assert np.all((a >= 0.0) & (a < 2.0 * np.pi)), (label, key)
            a = got["phi_concentration"] * np.exp(1j * a)
            b = expected["phi_concentration"] * np.exp(1j * b)
        error = np.abs(a - b)
        bound = atol + rtol * np.abs(b)
        assert np.all(error <= bound), (label, key, float(error.max()), float((error / bound).max()))


@pytest.fixture(scope="module")
def shipped() -> LeakNet:
    model, _ = load_model(pretrained_path("classifier"))
    return model.eval()


def random_model(params: ModelParams, seed: int) -> LeakNet:
    """A LeakNet with random weights, BatchNorm statistics and normalisation, in eval mode."""
    torch.manual_seed(seed)
    model = LeakNet(128, params)
    with torch.no_grad():
        for block in model.blocks:
            block.norm.running_mean.uniform_(-0.5, 0.5)
            block.norm.running_var.uniform_(0.5, 2.0)
            block.norm.weight.uniform_(0.5, 1.5)
            block.norm.bias.uniform_(-0.2, 0.2)
        model.angle_log_scale.fill_(0.7)
        for index in (model.gate_index, model.temperature_index):
            if index is not None:
                model.heads.weight[index].normal_(0.0, 0.1)
    stats = {
        "force_scale": [0.05, 0.07],
        "speed_scale": [0.01],
        "cond_mean": [0.6, 0.0, 4e5],
        "cond_std": [0.3, 0.02, 1e5],
        "size_mean": [1.0, -3.0],
        "size_std": [0.5, 0.3],
        "mf_mean": [1.0] * N_MF,
        "mf_std": [2.0] * N_MF,
        "speed_max": [1.0],
    }
    model.set_normalisation(stats)
    return model.eval()


def test_the_shipped_leaknet_matches_the_eager_model(shipped):
    net = CompiledLeakNet(shipped)
    for seed, n in enumerate((1, 3, 16, 37)):
        forces, speed, pressure, mf = windows(n, seed, mf=True)
        got = net(forces, speed, pressure, mf)
        assert_close(got, run_model(shipped, forces, speed, pressure, mf=mf), n)
        assert_close(got, eager_float64(shipped, forces, speed, pressure, mf), n, TIGHT, TIGHT)


@pytest.mark.parametrize(
    "params",
    [
        ModelParams(),
        ModelParams(mf_inputs=True, angle_temperature=True, centring=True),
        ModelParams(
            channels=(8, 12),
            kernel_sizes=(5, 3),
            strides=(2, 3),
            hidden=20,
            templates=1,
            template_taps=9,
            speed_envelope=True,
            centring=True,
            centring_use="selection",
        ),
    ],
    ids=["plain", "mf-temperature-centring", "two-blocks-one-template-envelope"],
)
def test_other_architectures_match_the_eager_model(params):
    model = random_model(params, 3)
    net = CompiledLeakNet(model)
    forces, speed, pressure, mf = windows(21, 4, mf=params.mf_inputs)
    got = net(forces, speed, pressure, mf)
    assert_close(got, run_model(model, forces, speed, pressure, mf=mf), params)
    assert_close(got, eager_float64(model, forces, speed, pressure, mf), params, TIGHT, TIGHT)


def test_a_window_has_the_same_bits_in_any_batch(shipped):
    """Alone, at any place of a batch of any size, serial or threaded (PARALLEL_MIN_ROWS)."""
    net = CompiledLeakNet(shipped)
    n = 2 * PARALLEL_MIN_ROWS + 5
    forces, speed, pressure, mf = windows(n, 7, mf=True)
    alone = [net(forces[i : i + 1], speed[i : i + 1], pressure[i : i + 1], mf[i : i + 1]) for i in range(0, n, 9)]
    rows = list(range(0, n, 9))
    for size in (2, 5, 16, PARALLEL_MIN_ROWS, n):
        for start in (0, n - size):
            batch = net(
                forces[start : start + size],
                speed[start : start + size],
                pressure[start : start + size],
                mf[start : start + size],
            )
            for i, single in zip(rows, alone):
                if start <= i < start + size:
                    for key in OUTPUT_KEYS:
                        assert np.array_equal(batch[key][i - start], single[key][0]), (size, start, i, key)


def test_inputs_of_the_wrong_shape_are_refused(shipped):
    net = CompiledLeakNet(shipped)
    forces, speed, pressure, mf = windows(2, 0, mf=True)
    with pytest.raises(ValueError, match=r"mf must have shape \(2, 7\), got None"):
        net(forces, speed, pressure)
    with pytest.raises(ValueError, match=r"forces must be \(N, 128, 2\)"):
        net(forces[:, :100], speed, pressure, mf)
    empty = net(forces[:0], speed[:0], pressure[:0], mf[:0])
    assert all(empty[key].shape == (0,) for key in OUTPUT_KEYS)


def test_the_detectors_forward_option():
    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config

    params = build_config(version="v4").simulator
    compiled = make_detector("pretrained", params, batch_invariant=True)
    eager = make_detector({"kind": "pretrained", "forward": "eager"}, params, batch_invariant=True)
    assert compiled.forward == "compiled" and compiled.implementation == {
        "forward": "compiled",
        "batch_invariant": True,
    }
    assert eager.forward == "eager" and eager.inference_graph() is not None
    forces, speed, pressure, _ = windows(6, 5, mf=False)
    a, b = compiled.predict(forces, speed, pressure), eager.predict(forces, speed, pressure)
    assert set(a) == set(b)
    assert_close({k: a[k] for k in OUTPUT_KEYS}, {k: b[k] for k in OUTPUT_KEYS}, "detector")
    with pytest.raises(
        ConfigError, match=r"TorchDetector\.forward must be one of \('compiled', 'eager'\) or None, got 'fast'"
    ):
        make_detector({"kind": "pretrained", "forward": "fast"}, params)
