"""Training of the leak classifier/regressor: epochs of detector-call windows, validation,
early stopping, the false-alarm threshold, checkpoints and resume.

Each epoch draws, from every training trace, one detector call (a W-sample window, see
:mod:`leakgym.datasets.generate`): for a leak trace one whose lag lies in
``training.positive_lag_range``, for a leak-free trace any call. So the windows a model sees
move across epochs like the environment's calls do. The draws and the weight initialisation
come from torch generators seeded by ``config.seed``; with the same thread count a run is
deterministic on the CPU, and ``--resume`` from ``last.pt`` continues it exactly (the
optimiser, scheduler and generator states are in the checkpoint).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from leakgym import __version__
from leakgym.datasets import TraceSplit, load_dataset
from leakgym.io.errors import CheckpointError
from leakgym.io.integrity import sha256_file
from leakgym.io.jsonfiles import atomic_write_json
from leakgym.io.jsonfiles import json_safe as _json_safe
from leakgym.io.locks import locks_output
from leakgym.learned.checkpoint import read_checkpoint, save_checkpoint
from leakgym.learned.model import LeakNet, window_score
from leakgym.validation import ConfigError, to_dict

from .config import ClassifierConfig, classifier_config
from .losses import loss_terms
from .metrics import angle_error, roc_auc
from .validation_fits import power_calibration as _power_calibration
from .validation_fits import temperature as _temperature
from .validation_fits import threshold as _threshold

LOG_EPS = 1e-6  # floor of |F_z| (N) inside the log target: a leak passed at speed can seal badly


def _side_changes(speed: torch.Tensor, event: torch.Tensor) -> torch.Tensor:
    """(N, L - 1) bool: between samples j and j + 1 the robot crosses the event's position.

    The position relative to the event sample ``t_e``, ``x(t) - x(t_e) = sum v T_s``, changes
    sign at each crossing; a sample exactly there is no side, so it takes the last side before
    it. The sample time only scales the position, so it is not needed."""
    position = torch.cumsum(speed.to(torch.float64), dim=1)
    at_event = position.gather(1, event.clamp(0, speed.shape[1] - 1)[:, None])
    side = torch.sign(position - at_event)
    index = torch.where(side != 0, torch.arange(side.shape[1]), 0)
    filled = side.gather(1, torch.cummax(index, dim=1).values)
    return (filled[:, 1:] * filled[:, :-1]) < 0


def recrossed_leaks(speed: torch.Tensor, event: torch.Tensor, leak: torch.Tensor) -> torch.Tensor:
    """(N,) bool: leak traces in which the robot crosses the leak's position more than once
    (a reversal over it). ``speed`` (N, L), ``event`` (N,) int (the stored label: the sample
    nearest the leak), ``leak`` (N,) bool."""
    if speed.shape[0] == 0:
        return torch.zeros(0, dtype=torch.bool)
    return leak & (event >= 0) & (_side_changes(speed, event).sum(dim=1) >= 2)


def other_crossings(
    speed: torch.Tensor, event: torch.Tensor, recrossed: torch.Tensor, min_separation: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(rows, samples)``: every crossing of the ``recrossed`` leaks (:func:`recrossed_leaks`)
    more than ``min_separation`` samples from the event sample (the sample just after the sign
    change), one entry each."""
    rows = torch.nonzero(recrossed).squeeze(1)
    if rows.numel() == 0:
        return rows, rows.clone()
    changes = _side_changes(speed[rows], event[rows])
    r, j = torch.nonzero(changes, as_tuple=True)
    sample = j + 1
    far = (sample - event[rows][r]).abs() > min_separation
    return rows[r[far]], sample[far]


@dataclass
class TraceTensors:
    """One split's traces as CPU tensors, and the detector-call layout."""

    forces: torch.Tensor  # (N, L, 2) float32
    speed: torch.Tensor  # (N, L) float32
    pressure: torch.Tensor  # (N,)
    leak: torch.Tensor  # (N,) float32 0/1
    phi: torch.Tensor
    fz: torch.Tensor
    diameter: torch.Tensor
    event: torch.Tensor  # (N,) int64, -1 without a feature
    window: int
    stride: int
    calls: int
    mf: torch.Tensor | None = None  # (N, C, N_MF) float32: the matched filter's inputs of every call
    recrossed: torch.Tensor | None = None  # (N,) bool: a leak trace whose robot crosses the leak again

    @classmethod
    def from_split(cls, split: TraceSplit, max_traces: int = 0) -> TraceTensors:
        n = len(split) if max_traces <= 0 else min(max_traces, len(split))

        def get(name, dtype=torch.float32):
            return torch.from_numpy(np.array(split[name][:n])).to(dtype)

        return cls(
            forces=get("forces"),
            speed=get("speed"),
            pressure=get("pressure"),
            leak=get("leak"),
            phi=get("phi"),
            fz=get("fz_peak").clamp_min(LOG_EPS),
            diameter=get("diameter"),
            event=get("event_sample", torch.int64),
            window=split.window_samples,
            stride=split.stride,
            calls=split.calls,
        )

    def __len__(self) -> int:
        return int(self.leak.shape[0])

    def with_every_crossing(self) -> TraceTensors:
        """These traces plus, for each leak the robot crosses again (a reversal over it), a
        copy labelled at each other crossing (:func:`other_crossings`, more than a control
        step from the stored event sample): every pass over the leak is then a positive at
        its own lags. The copies are recrossed, so ``skip_recrossed`` draws no out-of-band
        call from any of them. The matched filter's inputs are attached afterwards."""
        if self.mf is not None:
            raise RuntimeError("with_every_crossing goes before attach_matched_filter")
        recrossed = recrossed_leaks(self.speed, self.event, self.leak > 0.5)
        rows, sample = other_crossings(self.speed, self.event, recrossed, self.stride)
        every = torch.cat([torch.arange(len(self)), rows])

        def grow(t: torch.Tensor) -> torch.Tensor:
            return t[every]

        out = TraceTensors(
            forces=grow(self.forces),
            speed=grow(self.speed),
            pressure=grow(self.pressure),
            leak=grow(self.leak),
            phi=grow(self.phi),
            fz=grow(self.fz),
            diameter=grow(self.diameter),
            event=torch.cat([self.event, sample]),
            window=self.window,
            stride=self.stride,
            calls=self.calls,
        )
        out.recrossed = torch.cat([recrossed, torch.ones(rows.numel(), dtype=torch.bool)])
        return out

    def attach_matched_filter(self, inputs, chunk: int = 16384) -> None:
        """Compute the matched filter's inputs (:class:`leakgym.learned.mf_inputs.MatchedFilterInputs`)
        of every call of every trace once, for a model with ``mf_inputs``."""
        rows, calls = self.all_calls(torch.arange(len(self)))
        parts = []
        for start in range(0, rows.numel(), chunk):
            b = self.batch(rows[start : start + chunk], calls[start : start + chunk])
            parts.append(torch.from_numpy(inputs(b["forces"].numpy(), b["speed"].numpy())))
        self.mf = torch.cat(parts).reshape(len(self), self.calls, -1)

    def call_range(self, lag_range: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
        """Per trace the first and last eligible call (``first > last``: none)."""
        lo, hi = lag_range
        positive = self.leak > 0.5
        # lag = event - k S in [lo, hi]  <=>  k in [ceil((event - hi) / S), floor((event - lo) / S)]
        first = torch.div(self.event - hi + self.stride - 1, self.stride, rounding_mode="floor").clamp_min(0)
        last = torch.div(self.event - lo, self.stride, rounding_mode="floor").clamp_max(self.calls - 1)
        first = torch.where(positive, first, torch.zeros_like(first))
        last = torch.where(positive, last, torch.full_like(last, self.calls - 1))
        return first, last

    def draw_calls(
        self,
        generator: torch.Generator,
        lag_range: tuple[int, int],
        out_of_band_fraction: float = 0.0,
        skip_recrossed: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One call per trace: ``(rows, calls, target)``.

        A leak-free trace gives any call (target 0). A leak trace gives, with probability
        ``out_of_band_fraction``, a call whose window holds the leak at a lag outside
        ``lag_range`` (target 0: the detector should fire when the leak is well placed, so
        that the strongest of successive calls locates it), else a call with the lag in the
        band (target 1). With ``skip_recrossed``, a trace whose robot crosses the leak again
        (:attr:`recrossed`, from :func:`recrossed_leaks`) never gives the out-of-band call:
        its label counts lags from one crossing, so the other crossing would be trained as
        "no leak here". The random draws are the same either way. Traces without a fitting call are dropped.
        """
        first, last = self.call_range(lag_range)
        u = torch.rand(len(self), generator=generator, dtype=torch.float64)
        pick_out = torch.rand(len(self), generator=generator, dtype=torch.float64) < out_of_band_fraction
        span = (last - first + 1).clamp_min(1)
        calls = first + torch.minimum((u * span).long(), span - 1)
        positive = self.leak > 0.5
        # Calls holding the leak at all: lag = event - k S in [0, W).
        # (Under a policy-like speed profile the event may sit late in the trace, so the band
        # can be empty and every call that holds the leak lie before it.)
        k_min = torch.div(self.event - self.window + self.stride, self.stride, rounding_mode="floor").clamp_min(0)
        k_max = torch.div(self.event, self.stride, rounding_mode="floor").clamp_max(self.calls - 1)
        before = (torch.minimum(first, k_max + 1) - k_min).clamp_min(0)
        after_start = torch.maximum(last + 1, k_min)
        after = (k_max - after_start + 1).clamp_min(0)
        outside = before + after
        use_out = positive & pick_out & (outside > 0)
        if skip_recrossed:
            if self.recrossed is None:
                self.recrossed = recrossed_leaks(self.speed, self.event, positive)
            use_out = use_out & ~self.recrossed
        j = torch.minimum((u * outside.clamp_min(1)).long(), (outside - 1).clamp_min(0))
        out_calls = torch.where(j < before, k_min + j, after_start + (j - before))
        calls = torch.where(use_out, out_calls, calls)
        target = (positive & ~use_out).to(torch.float32)
        rows = torch.nonzero((last >= first) | use_out).squeeze(1)
        return rows, calls[rows], target[rows]

    def all_calls(self, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every call of the traces ``rows``."""
        k = torch.arange(self.calls)
        return rows.repeat_interleave(self.calls), k.repeat(rows.numel())

    def batch(
        self, rows: torch.Tensor, calls: torch.Tensor, target: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Windows and labels. ``leak`` (the detection target) is ``target`` if given (see
        ``draw_calls``); ``present`` marks windows that hold a leak at any lag in ``[0, W)``,
        on which the angle, size and lag are trained whatever the detection target."""
        idx = calls[:, None] * self.stride + torch.arange(self.window)[None, :]
        r = rows[:, None]
        lag = self.event[rows] - calls * self.stride
        present = (self.leak[rows] > 0.5) & (lag >= 0) & (lag < self.window)
        out = dict(
            forces=self.forces[r, idx],
            speed=self.speed[r, idx],
            pressure=self.pressure[rows],
            leak=self.leak[rows] if target is None else target,
            present=present.to(torch.float32),
            phi=self.phi[rows],
            fz=self.fz[rows],
            diameter=self.diameter[rows],
            lag=lag.to(torch.float32),
        )
        if self.mf is not None:
            out["mf"] = self.mf[rows, calls]
        return out


def normalisation_stats(
    tensors: TraceTensors, rows: torch.Tensor, calls: torch.Tensor, target: torch.Tensor
) -> dict[str, list]:
    """Input and target statistics of training windows (see :mod:`.model`)."""
    b = tensors.batch(rows, calls, target)
    x, cond = LeakNet.raw_inputs(b["forces"], b["speed"], b["pressure"])
    force_scale = x[:, :2].std(dim=(0, 2)).clamp_min(1e-6)
    speed_scale = x[:, 2].std().clamp_min(1e-3).reshape(1)
    positive = b["present"] > 0.5
    if positive.sum() < 2:
        raise ConfigError("the training split needs at least two leak windows")
    size = torch.stack([torch.log(b["fz"][positive]), torch.log(b["diameter"][positive])], dim=1)
    stats = {
        "force_scale": force_scale.tolist(),
        "speed_scale": speed_scale.tolist(),
        "cond_mean": cond.mean(0).tolist(),
        "cond_std": cond.std(0).clamp_min(1e-6).tolist(),
        "size_mean": size.mean(0).tolist(),
        "size_std": size.std(0).clamp_min(1e-6).tolist(),
    }
    if "mf" in b:
        stats.update(mf_mean=b["mf"].mean(0).tolist(), mf_std=b["mf"].std(0).clamp_min(1e-6).tolist())
    stats["speed_max"] = [float(cond[:, 0].max())]  # the fastest window (ModelParams.speed_envelope)
    return stats


def _schedule(total_steps: int, warmup_fraction: float) -> Callable[[int], float]:
    warmup = max(1, int(round(warmup_fraction * total_steps)))

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        progress = min(1.0, (step - warmup) / max(1, total_steps - warmup))
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    return factor


def evaluate_windows(
    model: LeakNet,
    tensors: TraceTensors,
    rows: torch.Tensor,
    calls: torch.Tensor,
    target: torch.Tensor,
    config: ClassifierConfig,
) -> dict[str, float]:
    """Validation loss terms, window ROC-AUC and phi MAE (deg) on fixed windows."""
    sums: dict[str, float] = {}
    n_pos = 0
    scores, leaks, phi_err = [], [], []
    model.eval()
    with torch.inference_mode():
        for start in range(0, rows.numel(), 4096):
            b = _with_centred(
                tensors.batch(rows[start : start + 4096], calls[start : start + 4096], target[start : start + 4096]),
                config.training,
            )
            heads = model(b["forces"], b["speed"], b["pressure"], b.get("mf"))
            terms = loss_terms(model, heads, b, config.training.loss)
            m = b["leak"].numel()
            p = int((b["present"] > 0.5).sum())
            for key, value in terms.items():
                weight = m if key == "detection" else p
                sums[key] = sums.get(key, 0.0) + float(value) * weight
            n_pos += p
            decoded = model.decode(heads)
            scores.append(window_score(heads, model.params.centring_use).numpy())
            leaks.append(b["leak"].numpy() > 0.5)
            pos = b["leak"] > 0.5  # phi MAE on the well-placed leak windows
            phi_err.append(angle_error(decoded["phi"][pos].numpy(), b["phi"][pos].numpy()))
    model.train()
    n = rows.numel()
    out = {key: value / (n if key == "detection" else max(n_pos, 1)) for key, value in sums.items() if key != "total"}
    w = config.training.loss
    out["loss"] = (
        out["detection"]
        + w.angle * out["angle"]
        + w.size * out["size"]
        + w.lag * out["lag"]
        + w.centre * out.get("centre", 0.0)
        + w.direction * out.get("direction", 0.0)
    )
    s, lk = np.concatenate(scores), np.concatenate(leaks)
    out["auc"] = roc_auc(s[lk], s[~lk])
    errors = np.concatenate(phi_err)
    out["phi_mae_deg"] = float(np.degrees(errors.mean())) if errors.size else float("nan")
    return out


class _TensorBoard:
    """TensorBoard scalars if ``torch.utils.tensorboard`` imports (tensorboard is optional)."""

    def __init__(self, directory: Path, enabled: bool) -> None:
        self.writer = None
        self.reason = "disabled in the config"
        if enabled:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as exc:
                self.reason = f"tensorboard is not installed ({exc}); pip install tensorboard to enable it"
            else:
                self.writer = SummaryWriter(log_dir=os.fspath(directory))
                self.reason = ""

    def scalars(self, step: int, values: Mapping[str, float], prefix: str) -> None:
        if self.writer is not None:
            for key, value in values.items():
                if isinstance(value, (int, float)) and math.isfinite(value):
                    self.writer.add_scalar(f"{prefix}/{key}", value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


# Settings a resumed run may change: where it runs and when it stops, not what it learns.
RESUME_MAY_CHANGE = ("threads", "tensorboard", "training.time_limit_s", "training.patience")


def _flatten(block: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in block.items():
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _check_resume_point(
    ckpt: Mapping[str, Any],
    resume: str | os.PathLike,
    config: ClassifierConfig,
    data: Path,
    manifest: Mapping[str, Any],
) -> None:
    """Refuse to resume from anything but the ``last.pt`` of a run on this dataset and config:
    a ``best.pt`` (its weights are the validated, possibly averaged ones, not the run's),
    another dataset (its manifest's SHA-256) or other training settings."""
    name = os.fspath(resume)
    flag = ckpt["training"].get("resume_point")
    if flag is None:  # written before the flag: last.pt is the one without a threshold
        flag = not math.isfinite(float(ckpt["detector"].get("threshold", 0.0)))
    if not flag:
        raise CheckpointError(
            f"--resume {name!r} is a best.pt (the validated weights of the best epoch, not the run's "
            "training state); resume from the run's last.pt"
        )
    stored = (ckpt.get("dataset") or {}).get("manifest_sha256")
    actual = sha256_file(data / "manifest.json")
    if stored != actual:
        raise CheckpointError(
            f"--resume {name!r} was trained on another dataset (manifest sha256 {stored}), "
            f"{os.fspath(data)!r} has {actual}: resume on the same dataset or start a new run"
        )
    before, now = _flatten(ckpt.get("config") or {}), _flatten(_json_safe(config.to_dict()))
    changed = sorted(
        key
        for key in set(before) | set(now)
        if key not in RESUME_MAY_CHANGE and _json_safe(before.get(key)) != now.get(key)
    )
    if changed:
        shown = ", ".join(f"{key}: {before.get(key)!r} -> {now.get(key)!r}" for key in changed[:5])
        raise CheckpointError(
            f"--resume {name!r} was trained with other settings ({shown}); only "
            f"{', '.join(RESUME_MAY_CHANGE)} may change on resume"
        )


def _dataset_info(data: Path, manifest: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "path": os.fspath(data),
        "seed": manifest["seed"],
        "manifest_sha256": sha256_file(data / "manifest.json"),
        "leakgym_version": manifest["leakgym_version"],
    }


@locks_output("out_dir", command="classifier")
def train_classifier(
    config: ClassifierConfig | Mapping[str, Any] | str | os.PathLike,
    data: str | os.PathLike,
    out_dir: str | os.PathLike,
    resume: str | os.PathLike | None = None,
    progress: bool = True,
    on_epoch_end: Callable[[int, dict], None] | None = None,
) -> dict[str, Any]:
    """Train a :class:`~.model.LeakNet` on the dataset at ``data``; write checkpoints to ``out_dir``.

    Writes ``out_dir/last.pt`` after every epoch, ``out_dir/best.pt`` whenever the validation
    loss improves (with the threshold for ``training.threshold_false_alarm_rate`` set on the
    validation negatives), ``history.json`` and, at the end, ``summary.json``.

    Parameters
    ----------
    config : ClassifierConfig, mapping or YAML path
    data : path
        A dataset directory from :func:`leakgym.datasets.generate_dataset`.
    out_dir : path
    resume : path, optional
        A ``last.pt`` to continue from (same model architecture and dataset layout).
    progress : bool
        Show tqdm progress bars.
    on_epoch_end : callable, optional
        ``on_epoch_end(epoch, metrics)`` after each epoch's checkpoint is written.

    Returns
    -------
    dict
        The summary (also in ``summary.json``).
    """
    from leakgym.progress import is_terminal, progress_bar

    config = classifier_config(config)
    tc = config.training
    torch.set_num_threads(config.threads)
    data, out_dir = Path(data), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dataset = load_dataset(data)
    for split in (tc.train_split, tc.val_split):
        if split not in dataset.split_names:
            raise ConfigError(
                f"training.{'train' if split == tc.train_split else 'val'}_split={split!r} is not a "
                f"split of {os.fspath(data)!r} (splits: {dataset.split_names})"
            )
    train = TraceTensors.from_split(dataset.split(tc.train_split), tc.max_train_traces)
    val = TraceTensors.from_split(dataset.split(tc.val_split), tc.max_val_traces)
    if tc.label_every_crossing:
        train, val = train.with_every_crossing(), val.with_every_crossing()
    window, stride = train.window, train.stride
    if tc.positive_lag_range[1] >= window:
        raise ConfigError(
            f"training.positive_lag_range={list(tc.positive_lag_range)} must lie inside the {window}-sample window"
        )
    if tc.positive_lag_range[1] - tc.positive_lag_range[0] + 1 < stride:
        raise ConfigError(
            f"training.positive_lag_range={list(tc.positive_lag_range)} is narrower than the "
            f"{stride}-sample control step, so some leaks are never in it"
        )
    if config.model.centring and tc.centred_lag_range is None:
        raise ConfigError("model.centring needs training.centred_lag_range (the lags of a centred leak), got None")
    mf_spec = None
    if config.model.mf_inputs:
        from leakgym.learned.mf_inputs import MatchedFilterInputs

        # The filter calibrated on the training split's simulation; the checkpoint stores its
        # settings so that TorchDetector rebuilds it and computes the same inputs online.
        inputs = MatchedFilterInputs(
            dataset.config.split_params(tc.train_split)[0], window, config.model.mf_calibration_samples
        )
        train.attach_matched_filter(inputs)
        val.attach_matched_filter(inputs)
        mf_spec = inputs.spec()
    generator = torch.Generator().manual_seed(config.seed)
    band, oob, skip = tc.positive_lag_range, tc.out_of_band_fraction, tc.skip_recrossed_out_of_band
    val_draw = val.draw_calls(torch.Generator().manual_seed(config.seed + 1), band, oob, skip)
    stats_draw = train.draw_calls(torch.Generator().manual_seed(config.seed + 2), band, oob, skip)
    with torch.random.fork_rng(devices=[]):  # weight init draws from torch's global RNG: keep it local
        torch.manual_seed(config.seed)
        model = LeakNet(window, config.model)
    model.set_normalisation(normalisation_stats(train, *stats_draw))
    averaged = _weight_average(model, tc.weight_average_decay)
    optimizer = torch.optim.AdamW(model.parameters(), lr=tc.learning_rate, weight_decay=tc.weight_decay)
    steps_per_epoch = -(-len(train) // tc.batch_size)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, _schedule(tc.epochs * steps_per_epoch, tc.warmup_fraction))
    state = {"epoch": 0, "best_loss": math.inf, "best_epoch": 0, "stale": 0, "history": [], "elapsed_s": 0.0}
    if resume is not None:
        ckpt = read_checkpoint(resume)
        if ckpt["model"] != to_dict(config.model):
            raise CheckpointError(
                f"--resume {os.fspath(resume)!r}: its model {ckpt['model']} differs from the "
                f"config's {to_dict(config.model)}"
            )
        if ckpt["detector"]["window_samples"] != window or "training" not in ckpt:
            raise CheckpointError(
                f"--resume {os.fspath(resume)!r} does not match this dataset's {window}-sample "
                "windows or holds no training state (resume from last.pt)"
            )
        _check_resume_point(ckpt, resume, config, data, dataset.manifest)
        model.load_state_dict(ckpt["state_dict"])
        optimizer.load_state_dict(ckpt["training"]["optimizer"])
        scheduler.load_state_dict(ckpt["training"]["scheduler"])
        generator.set_state(ckpt["training"]["generator"])
        if averaged is not None:
            averaged.load_state_dict(ckpt["training"]["averaged"])
        state.update({k: ckpt["training"][k] for k in state})
    board = _TensorBoard(out_dir / "tensorboard", config.tensorboard)
    if board.reason and config.tensorboard and progress:
        print(f"note: TensorBoard logging off: {board.reason}")
    base = {
        "config": config.to_dict(),
        "model": to_dict(config.model),
        "dataset": _dataset_info(data, dataset.manifest),
    }
    detector_info = {
        "window_samples": window,
        "sample_rate_hz": dataset.sample_rate_hz,
        "stride": stride,
        "positive_lag_range": list(tc.positive_lag_range),
        # windows touching a standstill score 0 (TorchDetector), as in the matched filter
        "standstill_speed": 2.0 * dataset.config.simulator_params(None).contact.smoothing_speed,
    }
    if mf_spec is not None:
        detector_info["matched_filter"] = mf_spec
    started = time.perf_counter() - state["elapsed_s"]
    neg_rows = torch.nonzero(val.leak < 0.5).squeeze(1)
    try:
        while state["epoch"] < tc.epochs and state["stale"] < tc.patience:
            epoch = state["epoch"] + 1
            model.train()
            rows, calls, target = train.draw_calls(generator, band, oob, skip)
            order = torch.randperm(rows.numel(), generator=generator)
            rows, calls, target = rows[order], calls[order], target[order]
            running, count = 0.0, 0
            starts = range(0, rows.numel(), tc.batch_size)
            # a batch bar only on a terminal: in a log the per-epoch line says enough
            bar = progress_bar(
                len(starts),
                desc=f"epoch {epoch}/{tc.epochs}",
                unit="batch",
                enabled=progress and is_terminal(),
                leave=False,
            )
            for start in starts:
                sl = slice(start, start + tc.batch_size)
                b = _with_centred(train.batch(rows[sl], calls[sl], target[sl]), tc)
                heads = model(b["forces"], b["speed"], b["pressure"], b.get("mf"))
                terms = loss_terms(model, heads, b, tc.loss)
                optimizer.zero_grad(set_to_none=True)
                terms["total"].backward()
                optimizer.step()
                scheduler.step()
                if averaged is not None:
                    averaged.update_parameters(model)
                running += float(terms["total"].detach()) * b["leak"].numel()
                count += b["leak"].numel()
                bar.update(1)
                if progress:
                    bar.set_postfix_str(f"loss={running / count:.4f}")
            bar.close()
            metrics = {
                "epoch": epoch,
                "train_loss": running / max(count, 1),
                "learning_rate": scheduler.get_last_lr()[0],
            }
            saved = model if averaged is None else averaged.module  # what is validated and saved
            metrics.update({f"val_{k}": v for k, v in evaluate_windows(saved, val, *val_draw, config).items()})
            state["elapsed_s"] = time.perf_counter() - started
            metrics["elapsed_s"] = state["elapsed_s"]
            improved = metrics["val_loss"] < state["best_loss"]
            state["epoch"] = epoch
            if improved:
                state.update(best_loss=metrics["val_loss"], best_epoch=epoch, stale=0)
            else:
                state["stale"] += 1
            state["history"].append(metrics)
            board.scalars(epoch, metrics, "epoch")
            training_state = {
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "generator": generator.get_state(),
                **{k: state[k] for k in state},
            }
            if averaged is not None:
                training_state["averaged"] = averaged.state_dict()
            payload = {**base, "normalisation": model.normalisation(), "training": training_state}
            if improved:
                threshold = _threshold(
                    saved, val, neg_rows, tc.threshold_false_alarm_rate, detector_info["standstill_speed"]
                )
                if tc.angle_calibration == "power":
                    scale, power = _power_calibration(saved, val)
                    threshold.update(phi_concentration_scale=scale, phi_concentration_power=power)
                    metrics["phi_concentration_power"] = power
                else:
                    threshold["phi_concentration_scale"] = _temperature(saved, val, *val_draw)
                metrics["phi_concentration_scale"] = threshold["phi_concentration_scale"]
                save_checkpoint(
                    out_dir / "best.pt",
                    {
                        **payload,
                        "training": {**training_state, "resume_point": False},  # its weights are not the run's
                        "state_dict": saved.state_dict(),
                        "detector": {**detector_info, **threshold},
                        "metrics": metrics,
                    },
                )
            # last.pt resumes training: the weights themselves (the average is in its training state)
            save_checkpoint(
                out_dir / "last.pt",
                {
                    **payload,
                    "training": {**training_state, "resume_point": True},
                    "state_dict": model.state_dict(),
                    "detector": {**detector_info, "threshold": math.inf, "false_alarm_rate": None},
                    "metrics": metrics,
                },
            )
            atomic_write_json(out_dir / "history.json", _json_safe(state["history"]))
            if progress:
                print(
                    f"epoch {epoch}: train {metrics['train_loss']:.4f}  val {metrics['val_loss']:.4f}  "
                    f"AUC {metrics['val_auc']:.4f}  phi MAE {metrics['val_phi_mae_deg']:.2f} deg"
                    f"{'  *' if improved else ''}  ({metrics['elapsed_s']:.0f} s)"
                )
            if on_epoch_end is not None:
                on_epoch_end(epoch, metrics)
            # Stop when another epoch like the last one would pass the time limit.
            epoch_s = state["elapsed_s"] - (state["history"][-2]["elapsed_s"] if len(state["history"]) > 1 else 0.0)
            if tc.time_limit_s and state["elapsed_s"] + epoch_s > tc.time_limit_s:
                break
    finally:
        board.close()
    summary = {
        "leakgym_version": __version__,
        "epochs": state["epoch"],
        "best_epoch": state["best_epoch"],
        "best_val_loss": state["best_loss"],
        "train_time_s": state["elapsed_s"],
        "train_traces": len(train),
        "val_traces": len(val),
        "threads": config.threads,
        "best": state["history"][state["best_epoch"] - 1] if state["best_epoch"] else None,
        "checkpoint": os.fspath(out_dir / "best.pt"),
    }
    atomic_write_json(out_dir / "summary.json", _json_safe(summary))
    return summary


def _with_centred(batch: dict[str, torch.Tensor], tc) -> dict[str, torch.Tensor]:
    """``batch`` plus the centring head's target ``centred`` (a leak in the window at a lag in
    ``tc.centred_lag_range``) and the rows it is trained on, ``centre_rows``
    (``tc.centring_windows``: those holding a leak, or all), when the range is given."""
    if tc.centred_lag_range is not None:
        lo, hi = tc.centred_lag_range
        present = batch["present"] > 0.5
        batch["centred"] = (present & (batch["lag"] >= lo) & (batch["lag"] <= hi)).to(torch.float32)
        batch["centre_rows"] = present if tc.centring_windows == "leak" else torch.ones_like(present)
    return batch


def _weight_average(model: LeakNet, decay: float):
    """An exponential moving average of ``model``'s weights and buffers (None for decay 0)."""
    if decay == 0.0:
        return None
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)
