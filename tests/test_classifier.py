"""LeakNet: head shapes, input invariances, the seam-free angular loss, overfitting a tiny
batch, deterministic training and exact resume, and checkpoints that load or refuse."""

from __future__ import annotations

import math
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from leakgym.io.errors import CheckpointError
from leakgym.learned.checkpoint import load_model, read_checkpoint, save_checkpoint
from leakgym_agents.detection.config import classifier_config
from leakgym.config.overrides import parse_overrides
from leakgym.learned.model import LeakNet, ModelParams, run_model
from leakgym_agents.detection.losses import LossWeights, angular_loss, direction_loss, loss_terms
from leakgym_agents.detection.train import train_classifier
from leakgym.version import __version__
from leakgym.datasets.config import dataset_config
from leakgym.datasets.generate import generate_dataset, simulate_batch
from leakgym.config.checks import ConfigError
from leakgym.config.build import to_dict

ROOT = Path(__file__).resolve().parents[1]
TINY_DATA = ROOT / "configs" / "dataset" / "tiny.yaml"
TINY_MODEL = ROOT / "configs" / "classifier" / "tiny.yaml"
PARAMS = ModelParams(channels=(8, 8), kernel_sizes=(9, 5), strides=(4, 2), hidden=16, templates=2, template_taps=9)


def windows(n: int, seed: int = 0, call: int = 1, **sampling):
    """``n`` tiny-config windows of call ``call`` (by default one that holds each leak at a lag
    of 24-43 of its 64 samples) with the leak labels of their traces; constant speeds unless
    ``sampling`` asks for other profiles."""
    constant = {"constant": 1.0, "jitter": 0.0, "accelerate": 0.0, "stop": 0.0, "reversal": 0.0}
    config = dataset_config(TINY_DATA, sampling={"profiles": constant, **sampling})
    params, samp = config.split_params("train")
    data = simulate_batch(params, samp, config, n, np.random.default_rng(seed))
    w, s = config.window_samples, params.timing.samples_per_control_step
    lag = (data["event_sample"] - call * s).astype(np.float32)
    cut = slice(call * s, call * s + w)
    return {
        "forces": torch.from_numpy(data["forces"][:, cut].copy()),
        "speed": torch.from_numpy(data["speed"][:, cut].copy()),
        "pressure": torch.from_numpy(data["pressure"]),
        "leak": torch.from_numpy(data["leak"].astype(np.float32)),
        "phi": torch.from_numpy(data["phi"]),
        "fz": torch.from_numpy(np.maximum(data["fz_peak"], 1e-6)),
        "diameter": torch.from_numpy(data["diameter"]),
        "lag": torch.from_numpy(lag),
    }


STATS = {
    "force_scale": [0.2, 0.3],
    "speed_scale": [0.05],
    "cond_mean": [0.6, 0.0, 3.5e5],
    "cond_std": [0.3, 0.01, 1.4e5],
    "size_mean": [-1.0, -6.0],
    "size_std": [1.0, 0.5],
}


def fresh_model(window: int = 64, seed: int = 0) -> LeakNet:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = LeakNet(window, PARAMS).eval()
    model.set_normalisation(STATS)
    return model


def test_heads_have_the_right_shapes_and_ranges():
    model = fresh_model()
    b = windows(12)
    heads = model(b["forces"], b["speed"], b["pressure"])
    assert heads["logit"].shape == (12,) and heads["angle"].shape == (12, 2)
    assert heads["size"].shape == (12, 2) and heads["size_log_var"].shape == (12, 2) and heads["lag"].shape == (12,)
    decoded = model.decode(heads)
    assert torch.all((decoded["phi"] >= 0) & (decoded["phi"] < 2 * math.pi))
    assert torch.all(decoded["fz"] > 0) and torch.all(decoded["diameter"] > 0)
    assert torch.all((decoded["probability"] > 0) & (decoded["probability"] < 1))
    out = run_model(model, b["forces"].numpy(), b["speed"].numpy(), b["pressure"].numpy(), batch_size=5)
    assert set(out) >= {"score", "phi", "fz", "diameter", "lag"} and out["score"].shape == (12,)
    assert np.all(out["score"] > 0)  # softplus score: positive, as the environment's threshold needs


def test_outputs_ignore_offsets_and_reversal_flips_only_the_sign():
    """Per-channel offsets (sensor drift) change nothing; negating forces and speed (the same
    leak passed in reverse) gives the same estimates."""
    model = fresh_model()
    b = windows(8)
    base = model.decode(model(b["forces"], b["speed"], b["pressure"]))
    shifted = model.decode(model(b["forces"] + torch.tensor([0.07, -0.03]), b["speed"], b["pressure"]))
    reversed_ = model.decode(model(-b["forces"], -b["speed"], b["pressure"]))
    for key in ("logit", "phi", "fz", "lag"):
        torch.testing.assert_close(shifted[key], base[key], atol=2e-4, rtol=2e-4)
        torch.testing.assert_close(reversed_[key], base[key], atol=1e-5, rtol=1e-5)


def test_angular_loss_has_no_seam_at_two_pi():
    eps = 0.01
    # The same angular error, straddling 0 = 2 pi or not: the same loss and gradient.
    for kappa in (0.5, 5.0, 50.0):
        a = kappa * torch.tensor([[math.cos(eps), math.sin(eps)]], requires_grad=True)
        loss_wrap = angular_loss(a, torch.tensor([2 * math.pi - eps]))
        (g_wrap,) = torch.autograd.grad(loss_wrap.sum(), a)
        b = kappa * torch.tensor([[math.cos(3 * eps), math.sin(3 * eps)]], requires_grad=True)
        loss_plain = angular_loss(b, torch.tensor([eps]))
        torch.testing.assert_close(loss_wrap, loss_plain)
        rotate = torch.tensor([[math.cos(2 * eps), -math.sin(2 * eps)], [math.sin(2 * eps), math.cos(2 * eps)]])
        (g_plain,) = torch.autograd.grad(loss_plain.sum(), b)
        torch.testing.assert_close(g_wrap @ rotate.T, g_plain, atol=1e-6, rtol=1e-5)
    # It is the von Mises negative log-likelihood: minimum at the truth, max opposite.
    phi = torch.linspace(0, 2 * math.pi, 73)[:-1]
    a = 3.0 * torch.stack([torch.cos(phi), torch.sin(phi)], 1)
    losses = angular_loss(a, torch.full((72,), 0.0))
    assert int(torch.argmin(losses)) == 0 and int(torch.argmax(losses)) == 36
    expected = -3.0 * torch.cos(phi) + math.log(torch.special.i0(torch.tensor(3.0)))
    torch.testing.assert_close(losses, expected, atol=1e-5, rtol=1e-5)
    # A naive squared error on the angle does have the seam this loss avoids.
    naive = (torch.tensor(eps) - torch.tensor(2 * math.pi - eps)) ** 2
    assert naive > 100 * (2 * eps) ** 2


def test_direction_loss_is_one_minus_the_cosine_of_the_error_whatever_the_concentration():
    phi = torch.linspace(0, 2 * math.pi, 73)[:-1]
    for kappa in (1e-3, 1.0, 300.0):
        a = kappa * torch.stack([torch.cos(phi + 0.4), torch.sin(phi + 0.4)], 1)
        torch.testing.assert_close(direction_loss(a, phi), torch.full((72,), 1.0 - math.cos(0.4)), atol=1e-5, rtol=0)
    # its pull on the direction does not fade with kappa, unlike the von Mises term's
    grads = []
    for kappa in (0.01, 10.0):
        mu = torch.tensor(0.3, requires_grad=True)

        def row():
            return (kappa * torch.stack([torch.cos(mu), torch.sin(mu)]))[None]

        (g,) = torch.autograd.grad(direction_loss(row(), torch.tensor([0.0])).sum(), mu)
        (g_vm,) = torch.autograd.grad(angular_loss(row(), torch.tensor([0.0])).sum(), mu)
        grads.append((float(g), float(g_vm)))
    assert grads[0][0] == pytest.approx(math.sin(0.3), rel=1e-5) and grads[1][0] == pytest.approx(
        math.sin(0.3), rel=1e-5
    )
    assert grads[1][1] == pytest.approx(1000 * grads[0][1], rel=1e-4)
    # off by default; with a weight it enters the total, and the report
    model = fresh_model()
    b = windows(16, seed=2)
    with torch.no_grad():
        heads = model(b["forces"], b["speed"], b["pressure"])
    plain = loss_terms(model, heads, b, LossWeights())
    weighted = loss_terms(model, heads, b, LossWeights(direction=0.5))
    assert "direction" not in plain
    positive = b["leak"] > 0.5
    want = direction_loss(heads["angle"][positive], b["phi"][positive]).mean()
    torch.testing.assert_close(weighted["direction"], want)
    torch.testing.assert_close(weighted["total"], plain["total"] + 0.5 * want)
    with pytest.raises(ConfigError, match="direction"):
        LossWeights(direction=-1.0)


@pytest.fixture
def one_thread():
    """Tiny tensors run fastest on one thread (and a busy machine punishes two)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_a_tiny_model_overfits_a_tiny_batch(one_thread):
    b = windows(48, seed=4)
    # The whole run on its own seed: dropout draws from torch's global generator, which the
    # tests before this one would otherwise leave in a state that depends on the test order.
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        model = LeakNet(
            64,
            ModelParams(
                channels=(16, 16), kernel_sizes=(9, 5), strides=(4, 2), hidden=32, templates=2, template_taps=9
            ),
        )
        model.set_normalisation(STATS)
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
        for _ in range(900):
            out = model(b["forces"], b["speed"], b["pressure"])
            terms = loss_terms(model, out, b, LossWeights(angle=0.2, size=0.5))
            optimizer.zero_grad()
            terms["total"].backward()
            optimizer.step()
    model.eval()
    with torch.no_grad():
        decoded = model.decode(model(b["forces"], b["speed"], b["pressure"]))
    leak = b["leak"] > 0.5
    assert torch.all((decoded["probability"] > 0.5) == leak)
    error = torch.abs(torch.remainder(decoded["phi"][leak] - b["phi"][leak] + math.pi, 2 * math.pi) - math.pi)
    # The median: whether one hard window overfits depends on the rounding of 900 Adam steps,
    # which varies with the convolution kernels' state left by earlier tests in the process.
    assert float(torch.rad2deg(error).median()) < 5.0
    assert float(torch.abs(torch.log(decoded["fz"][leak] / b["fz"][leak])).mean()) < 0.2
    assert float(torch.abs(decoded["lag"][leak] - b["lag"][leak]).mean()) < 5.0


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "tiny"
    generate_dataset(TINY_DATA, path, seed=0, progress=False)
    return path


def state_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_training_is_deterministic_and_resume_continues_exactly(tiny_data, tmp_path):
    config = classifier_config(TINY_MODEL, {"training": {"epochs": 3, "patience": 5}})
    summary = train_classifier(config, tiny_data, tmp_path / "a", progress=False)
    train_classifier(config, tiny_data, tmp_path / "b", progress=False)
    a, b = read_checkpoint(tmp_path / "a" / "last.pt"), read_checkpoint(tmp_path / "b" / "last.pt")
    assert summary["epochs"] == 3 and state_equal(a["state_dict"], b["state_dict"])

    def stop_after_first(epoch, metrics):
        if epoch == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_classifier(config, tiny_data, tmp_path / "c", progress=False, on_epoch_end=stop_after_first)
    assert read_checkpoint(tmp_path / "c" / "last.pt")["training"]["epoch"] == 1
    train_classifier(config, tiny_data, tmp_path / "c", resume=tmp_path / "c" / "last.pt", progress=False)
    c = read_checkpoint(tmp_path / "c" / "last.pt")
    assert c["training"]["epoch"] == 3 and state_equal(a["state_dict"], c["state_dict"])
    # best.pt carries what the detector needs, set on the validation negatives.
    best = read_checkpoint(tmp_path / "a" / "best.pt")
    assert best["detector"]["window_samples"] == 64 and math.isfinite(best["detector"]["threshold"])
    assert best["detector"]["false_alarm_rate"] == config.training.threshold_false_alarm_rate
    assert best["config"] == config.to_dict() and best["leakgym_version"] == __version__
    assert set(best["normalisation"]) >= {"force_scale", "cond_mean", "size_mean"}
    with pytest.raises(CheckpointError, match="model .* differs"):
        other = classifier_config(TINY_MODEL, {"model": {"hidden": 8}})
        train_classifier(other, tiny_data, tmp_path / "d", resume=tmp_path / "a" / "last.pt", progress=False)


def test_the_weight_average_is_what_best_pt_holds_and_it_resumes_exactly(tiny_data, tmp_path):
    """training.weight_average_decay: best.pt holds the moving average (its own weights, and
    what the validation loss was measured on); an interrupted run resumes to the same average."""
    config = classifier_config(TINY_MODEL, {"training": {"epochs": 3, "patience": 5, "weight_average_decay": 0.9}})
    summary = train_classifier(config, tiny_data, tmp_path / "a", progress=False)
    best, last = read_checkpoint(tmp_path / "a" / "best.pt"), read_checkpoint(tmp_path / "a" / "last.pt")
    average = {k.removeprefix("module."): v for k, v in last["training"]["averaged"].items() if k.startswith("module.")}
    assert summary["best_epoch"] == 3 and state_equal(best["state_dict"], average)
    assert not state_equal(best["state_dict"], last["state_dict"])

    def stop_after_first(epoch, metrics):
        if epoch == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_classifier(config, tiny_data, tmp_path / "c", progress=False, on_epoch_end=stop_after_first)
    train_classifier(config, tiny_data, tmp_path / "c", resume=tmp_path / "c" / "last.pt", progress=False)
    assert state_equal(read_checkpoint(tmp_path / "c" / "best.pt")["state_dict"], best["state_dict"])


def payload(model: LeakNet) -> dict:
    return {
        "config": {},
        "model": to_dict(model.params),
        "normalisation": model.normalisation(),
        "detector": {"window_samples": model.window_samples, "sample_rate_hz": 1000.0, "stride": 20, "threshold": 1.5},
        "state_dict": model.state_dict(),
    }


def test_checkpoint_round_trip_gives_equal_outputs(tmp_path):
    model = fresh_model(seed=3)
    save_checkpoint(tmp_path / "m.pt", payload(model))
    loaded, data = load_model(tmp_path / "m.pt")
    b = windows(10)
    expected = model.decode(model(b["forces"], b["speed"], b["pressure"]))
    got = loaded.decode(loaded(b["forces"], b["speed"], b["pressure"]))
    for key in expected:
        assert torch.equal(expected[key], got[key])
    assert not loaded.training and data["detector"]["threshold"] == 1.5
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]  # no temporary file left behind


class Payload:
    """Runs a command when unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_corrupt_foreign_and_malicious_checkpoints_are_refused(tmp_path):
    model = fresh_model()
    good = tmp_path / "good.pt"
    save_checkpoint(good, payload(model))
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="corrupt or not a torch checkpoint"):
        read_checkpoint(truncated)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        read_checkpoint(garbage)
    with pytest.raises(CheckpointError, match="does not exist"):
        read_checkpoint(tmp_path / "missing.pt")
    # Another leakgym version reads it; a format version outside the reader's range does not.
    old = tmp_path / "old.pt"
    data = torch.load(good, weights_only=True)
    data["leakgym_version"] = "0.0.1"
    torch.save(data, old)
    assert read_checkpoint(old)["leakgym_version"] == "0.0.1"
    data.update(format="leakgym.leaknet/9", format_version=9, format_compatible=[9, 9])
    torch.save(data, old)
    with pytest.raises(CheckpointError, match=r"format leakgym.leaknet/9.*reads leakgym.leaknet format versions 1-2"):
        read_checkpoint(old)
    data.update(format_compatible=[1, 9])  # a newer writer that declares itself readable by this reader
    torch.save(data, old)
    assert read_checkpoint(old)["format_version"] == 9
    # A torch file that is not ours.
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a leakgym.leaknet file"):
        read_checkpoint(foreign)
    # Weights that do not fit the architecture it names: nothing half-loaded comes back.
    wrong = tmp_path / "wrong.pt"
    bad = payload(model)
    bad["model"] = {**bad["model"], "hidden": 32}
    save_checkpoint(wrong, bad)
    with pytest.raises(CheckpointError, match="do not fit the stored architecture"):
        load_model(wrong)
    # A pickle that would run code.
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    torch.save(
        {**payload(model), "format": "leakgym.leaknet/1", "leakgym_version": __version__, "extra": Payload(marker)},
        evil,
    )
    with pytest.raises(CheckpointError, match="refused.*not plain data"):
        read_checkpoint(evil)
    plain = tmp_path / "evil.pkl"
    plain.write_bytes(pickle.dumps(Payload(marker), protocol=2))
    with pytest.raises(CheckpointError):
        read_checkpoint(plain)
    assert not marker.exists()


@pytest.mark.parametrize(
    "override, message",
    [
        ({"training": {"epoch": 3}}, r"unknown key\(s\) training\.epoch"),
        ({"training": {"learning_rate": -1.0}}, r"learning_rate must be > 0"),
        ({"model": {"kernel_sizes": [8, 5]}}, r"kernel_sizes\[0\] must be odd"),
        ({"model": {"strides": [4]}}, r"strides must have 2 entries"),
        ({"training": {"out_of_band_fraction": 1.0}}, r"out_of_band_fraction must be in \[0, 1\)"),
        ({"training": {"loss": {"angle": -1}}}, r"LossWeights\.angle must be >= 0"),
        ({"training": {"angle_calibration": "platt"}}, r"angle_calibration must be one of"),
    ],
)
def test_bad_classifier_config_names_the_field(override, message):
    with pytest.raises(ConfigError, match=message):
        classifier_config(TINY_MODEL, override)


def test_the_standstill_guard_option_sets_the_checkpoints_standstill_speed():
    """``training.standstill_guard`` (default on) stores ``2 v_eps`` as the detector's
    standstill speed; off stores 0, so every window is scored as the training draws them."""
    from types import SimpleNamespace

    from leakgym_agents.detection.checkpoints import detector_info

    data = dataset_config(TINY_DATA)
    dataset = SimpleNamespace(sample_rate_hz=1000.0, config=data)
    v_eps = data.simulator_params(None).contact.smoothing_speed
    guarded = detector_info(classifier_config(TINY_MODEL), dataset, 64, 16, None)
    off = detector_info(classifier_config(TINY_MODEL, {"training": {"standstill_guard": False}}), dataset, 64, 16, None)
    assert guarded["standstill_speed"] == 2.0 * v_eps > 0.0
    assert off["standstill_speed"] == 0.0
    assert {k: v for k, v in off.items() if k != "standstill_speed"} == {
        k: v for k, v in guarded.items() if k != "standstill_speed"
    }


def test_set_overrides_parse_as_yaml():
    assert parse_overrides(["training.epochs=5", "model.channels=[4, 4]", "tensorboard=false"]) == {
        "training": {"epochs": 5},
        "model": {"channels": [4, 4]},
        "tensorboard": False,
    }
    with pytest.raises(ConfigError, match="key=value"):
        parse_overrides(["training.epochs"])


def test_drawn_calls_lie_in_the_trace_and_hold_the_leak_where_labelled():
    """Every event position a speed profile can give (early, in the band, late, past every
    call's band): the drawn calls exist, positives hold the leak in the band, out-of-band
    leak calls hold it outside the band, and leak-free traces give any call."""
    from leakgym_agents.detection.trace_tensors import TraceTensors

    window, stride, calls = 64, 20, 4
    length = window + (calls - 1) * stride
    event = torch.arange(0, length)
    n = event.numel()
    leak = torch.ones(n)
    leak[::5] = 0.0
    event = torch.where(leak > 0.5, event, torch.full_like(event, -1))
    zeros = torch.zeros(n)
    tensors = TraceTensors(
        forces=torch.zeros(n, length, 2),
        speed=torch.ones(n, length),
        pressure=zeros,
        leak=leak,
        phi=zeros,
        fz=zeros + 1.0,
        diameter=zeros + 1e-3,
        event=event,
        window=window,
        stride=stride,
        calls=calls,
    )
    band = (4, 40)
    for seed in range(20):
        rows, k, target = tensors.draw_calls(torch.Generator().manual_seed(seed), band, out_of_band_fraction=0.5)
        assert torch.all((k >= 0) & (k < calls))
        lag = event[rows] - k * stride
        pos = target > 0.5
        assert torch.all((lag[pos] >= band[0]) & (lag[pos] <= band[1]))
        out = (leak[rows] > 0.5) & ~pos
        assert torch.all((lag[out] >= 0) & (lag[out] < window)) and torch.all(
            (lag[out] < band[0]) | (lag[out] > band[1])
        )
        assert torch.all(leak[rows][pos] > 0.5)
        batch = tensors.batch(rows, k, target)
        assert batch["forces"].shape == (rows.numel(), window, 2)


def test_a_trace_that_reverses_over_its_leak_is_recrossed_and_gives_no_out_of_band_call():
    """recrossed_leaks against hand-made kinematics: constant speed (one crossing), a reversal
    after the leak that comes back over it (two), one that turns before reaching it again
    (one), a stop on the leak then on (one), and a leak-free trace; skip_recrossed then keeps
    every out-of-band call but the recrossed trace's, with the same draws otherwise."""
    from leakgym_agents.detection.trace_tensors import TraceTensors
    from leakgym_agents.detection.labels import recrossed_leaks

    window, stride, calls = 64, 20, 4
    length = window + (calls - 1) * stride
    t = torch.arange(length, dtype=torch.float64)
    constant = torch.full((length,), 0.5)
    back_over = torch.where(t < 80, 0.5, -0.5)  # leak at 60: passed, then crossed again at 100
    turns_short = torch.where((t >= 70) & (t < 75), -0.5, 0.5)  # backs up half way to the leak, then on
    stop_on = torch.where((t >= 60) & (t < 90), 0.0, 0.5)  # stands on the leak, then drives on
    speed = torch.stack([constant, back_over, turns_short, stop_on, constant]).to(torch.float32)
    event = torch.tensor([60, 60, 60, 60, -1])
    leak = torch.tensor([True, True, True, True, False])
    assert recrossed_leaks(speed, event, leak).tolist() == [False, True, False, False, False]

    n = 200
    rows_of = torch.arange(n) % 5
    zeros = torch.zeros(n)
    tensors = TraceTensors(
        forces=torch.zeros(n, length, 2),
        speed=speed[rows_of],
        pressure=zeros,
        leak=leak[rows_of].to(torch.float32),
        phi=zeros,
        fz=zeros + 1.0,
        diameter=zeros + 1e-3,
        event=event[rows_of],
        window=window,
        stride=stride,
        calls=calls,
    )
    band = (30, 70)
    plain = tensors.draw_calls(torch.Generator().manual_seed(1), band, out_of_band_fraction=0.5)
    skipped = tensors.draw_calls(torch.Generator().manual_seed(1), band, out_of_band_fraction=0.5, skip_recrossed=True)
    out_plain = (tensors.leak[plain[0]] > 0.5) & (plain[2] < 0.5)
    out_skipped = (tensors.leak[skipped[0]] > 0.5) & (skipped[2] < 0.5)
    assert bool(out_plain[rows_of[plain[0]] == 1].any())  # the recrossed trace did give them
    assert not bool(out_skipped[rows_of[skipped[0]] == 1].any())
    others = rows_of[skipped[0]] != 1
    keep = rows_of[plain[0]] != 1
    for a, b in zip(plain, skipped):
        assert torch.equal(a[keep], b[others])

    # label_every_crossing: the recrossed trace gains a copy labelled at its other crossing
    # (back at the leak at sample 98: +0.5 up to sample 79, then -0.5)
    five = TraceTensors(
        forces=torch.arange(5.0)[:, None, None].expand(5, length, 2).clone(),
        speed=speed,
        pressure=torch.zeros(5),
        leak=leak.to(torch.float32),
        phi=torch.arange(5.0),
        fz=torch.ones(5),
        diameter=torch.full((5,), 1e-3),
        event=event,
        window=window,
        stride=stride,
        calls=calls,
    )
    every = five.with_every_crossing()
    assert len(every) == 6 and int(every.event[5]) in (98, 99) and float(every.phi[5]) == 1.0
    assert torch.equal(every.forces[5], five.forces[1]) and torch.equal(every.event[:5], event)
    assert every.recrossed.tolist() == [False, True, False, False, False, True]
    rows, k, target = every.draw_calls(torch.Generator().manual_seed(0), band, 0.5, skip_recrossed=True)
    copy = rows == 5
    lag = every.event[rows] - k * stride
    assert bool(copy.any()) and torch.all(target[copy] == 1.0)
    assert torch.all((lag[copy] >= band[0]) & (lag[copy] <= band[1]))


def test_speed_envelope_clamps_only_the_conditioning_speed_past_the_fastest_trained(tmp_path):
    """ModelParams.speed_envelope: windows up to ``speed_max`` give exactly the outputs of the
    same weights without it; faster ones read ``speed_max`` in the MLP and heads, so a window
    at 1.5x and at 2x the limit differ only through the template path (zeroed here)."""
    free = fresh_model(seed=4)
    envelope = LeakNet(64, ModelParams(**{**to_dict(PARAMS), "speed_envelope": True})).eval()
    envelope.load_state_dict({**free.state_dict(), "speed_max": torch.tensor([0.5])})
    assert envelope.normalisation()["speed_max"] == [0.5]
    b = windows(10)
    sign = torch.sign(b["speed"].mean(dim=1, keepdim=True))
    slow = b["speed"] * 0.3 / b["speed"].abs().mean(dim=1, keepdim=True)  # |v_bar| = 0.3 < 0.5
    a, e = free(b["forces"], slow, b["pressure"]), envelope(b["forces"], slow, b["pressure"])
    for key in a:
        assert torch.equal(a[key], e[key])
    fast = sign * torch.ones_like(b["speed"])  # constant: the speed channel (v - v_bar) is 0
    assert not torch.equal(
        free(b["forces"], fast * 0.75, b["pressure"])["logit"],
        envelope(b["forces"], fast * 0.75, b["pressure"])["logit"],
    )
    with torch.no_grad():
        envelope.templates.zero_()
    x, y = envelope(b["forces"], fast * 0.75, b["pressure"]), envelope(b["forces"], fast, b["pressure"])
    for key in x:
        torch.testing.assert_close(x[key], y[key], rtol=1e-5, atol=1e-6)
    # The limit travels with the checkpoint.
    save_checkpoint(tmp_path / "m.pt", payload(envelope))
    loaded, _ = load_model(tmp_path / "m.pt")
    assert loaded.params.speed_envelope and float(loaded.speed_max) == 0.5
