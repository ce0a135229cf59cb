"""Turn a detector specification (name, checkpoint path, mapping or object) into a detector."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

from ..simulator import SimulatorParams
from ..config.checks import ConfigError
from .protocol import check_detector
from ..estimation.input_reconstruction import InputReconstructor
from .matched_filter import MatchedFilterDetector
from ..shipped import pretrained_path

DETECTOR_NAMES = ("matched_filter", "input_reconstruction", "pretrained")


def detector_spec(spec: Any) -> Any:
    """``spec`` as :func:`make_detector` reads it, checked but not built: a name or a path
    becomes a mapping (``{"kind": ...}`` or ``{"checkpoint": ...}``), a mapping is copied,
    a detector object is returned as it is. A name, path or ``kind`` that
    :func:`make_detector` refuses raises :class:`ConfigError` here (so a config is refused
    before any detector is built)."""
    if spec is None or isinstance(spec, str) and spec in DETECTOR_NAMES:
        return {"kind": spec or "matched_filter"}
    if isinstance(spec, (str, os.PathLike)):
        if not os.fspath(spec).endswith(".pt"):
            raise ConfigError(f"detector={spec!r} is neither a detector name {DETECTOR_NAMES} nor a .pt checkpoint")
        return {"checkpoint": os.fspath(spec)}
    if isinstance(spec, Mapping):
        options = dict(spec)
        kind = options.get("kind", "matched_filter")
        if "checkpoint" not in options and kind not in DETECTOR_NAMES:
            raise ConfigError(f"detector.kind={kind!r} is unknown; valid: {DETECTOR_NAMES} or a checkpoint")
        return options
    return spec


def detector_file(spec: Any) -> Path | None:
    """The checkpoint file a detector spec loads (the shipped LeakNet for ``"pretrained"``), or
    None for a detector built without one (the matched filter, the input reconstructor, an object)."""
    spec = detector_spec(spec)
    if not isinstance(spec, Mapping):
        return None
    if "checkpoint" in spec:
        return Path(spec["checkpoint"])
    if spec.get("kind") == "pretrained":
        from ..shipped import pretrained_path

        return pretrained_path("classifier")
    return None


def make_detector(spec: Any, params: SimulatorParams, *, batch_invariant: bool = False):
    """Build the detector an environment runs in the loop.

    Parameters
    ----------
    spec : None, str, mapping or detector object
        ``None`` or ``"matched_filter"``: the model-based baseline with default settings;
        ``"input_reconstruction"``: the Kalman input-reconstruction detector;
        ``"pretrained"``: the LeakNet classifier shipped in the package
        (:func:`leakgym.shipped.pretrained_path`). :func:`detector_spec` checks a spec
        without building it.
        A path to a ``.pt`` checkpoint: a trained :class:`leakgym.learned.TorchDetector`.
        A mapping ``{"kind": "matched_filter", ...kwargs}`` or ``{"checkpoint": path, ...}``.
        Any object meeting :class:`~leakgym.detectors.LeakDetector` is used as it is.
    params : SimulatorParams
        The simulation the detector will see (sensor rate, drum, noise).
    batch_invariant : bool
        The environment's ``episode.batch_invariant``: a detector built from a spec (the
        matched filter, a LeakNet checkpoint, the input reconstructor) gets it unless the
        spec sets it. A detector object is used as it is.
    """
    spec = detector_spec(spec)
    if isinstance(spec, Mapping):
        options = dict(spec)
        if options.get("kind") == "pretrained" and "checkpoint" not in options:
            del options["kind"]
            try:
                options["checkpoint"] = os.fspath(pretrained_path("classifier"))
            except FileNotFoundError as exc:
                raise ConfigError(f"detector='pretrained': {exc}") from None
        if "checkpoint" in options:
            from ..learned.detector import TorchDetector  # late: it imports torch

            options.setdefault("batch_invariant", batch_invariant)
            return TorchDetector.from_checkpoint(options.pop("checkpoint"), params=params, **options)
        kind = options.pop("kind", "matched_filter")
        if kind == "matched_filter":
            options.setdefault("batch_invariant", batch_invariant)
            return MatchedFilterDetector(params, **options)

        options.setdefault("batch_invariant", batch_invariant)
        return InputReconstructor(params, **options)
    check_detector(spec)
    return spec
