"""Classifier checkpoints: atomic saving and strict, pickle-free loading.

A checkpoint is a ``torch.save`` of a plain dict (tensors, numbers, strings, lists, dicts):

* ``format`` (``FORMAT``), ``format_version`` and ``format_compatible`` (the reader versions
  that read it: :func:`leakgym.io.formats.check_format`), ``leakgym_version`` (recorded, not checked);
* ``provenance``: env id, implementation options and physics digest of its data
  (:func:`leakgym.provenance.provenance`; absent in format 1);
* ``config``: the :class:`~.config.ClassifierConfig` as a dict; ``model``: its ModelParams;
* ``normalisation``: the input and target statistics (also in the model's buffers);
* ``detector``: ``window_samples``, ``sample_rate_hz``, ``stride``, ``threshold`` (score
  units) and the false-alarm rate it was set for;
* ``dataset``: path, seed and manifest checksum of the training data;
* ``state_dict``: the weights; ``training``: optimiser, scheduler and generator states, epoch,
  history (what ``--resume`` needs).

It is written to a temporary file and moved into place (``leakgym.io.atomic.atomic_open``) and read
with ``torch.load(weights_only=True)``, which refuses any pickled object that is not plain
data, after every entry of the zip archive is checked against its CRC-32 (``torch.load``
does not check them). Every failure (unreadable, truncated or damaged file, a pickle with code in it, a foreign
format or a format version this reader does not read, weights that do not fit the stored architecture) raises
:class:`CheckpointError` saying which; no half-loaded model is ever returned.
"""

from __future__ import annotations

import io
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any, Mapping

import torch

from ..version import __version__
from ..io.errors import CheckpointError
from ..io.atomic import atomic_open
from ..io.integrity import zip_damage
from ..io.safe_torch import require_safe_torch
from ..config.checks import ConfigError
from ..config.build import from_dict
from ..io.formats import check_format, format_block
from .model import LeakNet, ModelParams

FORMAT_NAME = "leakgym.leaknet"
FORMAT_VERSION = 2
READS = (1, 2)  # format 2 adds only the provenance block
FORMAT = f"{FORMAT_NAME}/{FORMAT_VERSION}"
REQUIRED = ("format", "config", "model", "normalisation", "detector", "state_dict")
DETECTOR_KEYS = ("window_samples", "sample_rate_hz", "stride", "threshold")


def save_checkpoint(path: str | os.PathLike, payload: Mapping[str, Any]) -> None:
    """Write ``payload`` (with the format fields and ``leakgym_version`` added) atomically."""
    data = {**format_block(FORMAT_NAME, FORMAT_VERSION, READS), "leakgym_version": __version__, **payload}
    missing = [key for key in REQUIRED if key not in data]
    if missing:
        raise ValueError(f"checkpoint payload lacks {missing}")
    with atomic_open(path, "wb") as handle:
        torch.save(data, handle)


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load and validate a checkpoint's dict (weights not yet put in a model)."""
    path = Path(path)
    name = os.fspath(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {name!r} does not exist")
    require_safe_torch(path)
    try:
        raw = path.read_bytes()  # read once: the checks and the load see the same bytes
    except OSError as exc:
        raise CheckpointError(f"checkpoint {name!r} cannot be read: {exc.strerror or exc}") from None
    damage = zip_damage(io.BytesIO(raw))  # torch.load does not check the CRCs: a flipped byte would load
    if damage is not None:
        raise CheckpointError(f"checkpoint {name!r} is corrupt or not a torch checkpoint: {damage}")
    try:
        data = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CheckpointError(
            f"checkpoint {name!r} was refused: it holds objects that are not plain data, "
            f"and loading it would run code (torch.load weights_only=True): "
            f"{str(exc).splitlines()[0]}"
        ) from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile, KeyError) as exc:
        raise CheckpointError(
            f"checkpoint {name!r} is corrupt or not a torch checkpoint "
            f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        ) from None
    if not isinstance(data, dict):
        raise CheckpointError(f"checkpoint {name!r} is not a {FORMAT_NAME} checkpoint (format={type(data).__name__!r})")
    check_format(data, FORMAT_NAME, FORMAT_VERSION, READS, f"checkpoint {name!r}")
    missing = [key for key in REQUIRED if key not in data]
    if missing:
        raise CheckpointError(f"checkpoint {name!r} lacks {', '.join(missing)}")
    detector = data["detector"]
    if not isinstance(detector, dict) or any(key not in detector for key in DETECTOR_KEYS):
        raise CheckpointError(f"checkpoint {name!r}: 'detector' must hold {DETECTOR_KEYS}")
    return data


def model_from_checkpoint(data: Mapping[str, Any], name: str = "checkpoint") -> LeakNet:
    """A fresh :class:`LeakNet` in eval mode carrying the checkpoint's weights (all or nothing)."""
    try:
        params = from_dict(ModelParams, data["model"], prefix="model.")
        window = int(data["detector"]["window_samples"])
        model = LeakNet(window, params)
        stats = data["normalisation"]
        missing = [key for key in model.normalisation_keys if key not in stats]
        if missing:
            raise CheckpointError(f"normalisation lacks {missing}")
        model.load_state_dict(data["state_dict"], strict=True)
    except (ConfigError, RuntimeError, KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(
            f"{name}: the weights do not fit the stored architecture or are incomplete "
            f"({type(exc).__name__}: {str(exc).splitlines()[0]})"
        ) from None
    for key in model.normalisation_keys:
        try:
            stored = torch.as_tensor(stats[key], dtype=torch.float32).flatten()
        except (TypeError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"{name}: normalisation {key} is not an array of numbers ({exc})") from None
        buffer = getattr(model, key).flatten()
        if stored.shape != buffer.shape:
            raise CheckpointError(
                f"{name}: normalisation {key} has {stored.numel()} values, the model's buffer {buffer.numel()}"
            )
        if not torch.allclose(buffer, stored):
            raise CheckpointError(f"{name}: normalisation {key} disagrees with the model's buffers")
    return model.eval()


def load_model(path: str | os.PathLike) -> tuple[LeakNet, dict[str, Any]]:
    """``(model, checkpoint dict)`` for the checkpoint at ``path``."""
    data = read_checkpoint(path)
    return model_from_checkpoint(data, name=f"checkpoint {os.fspath(path)!r}"), data
