"""Turn a detector specification (name, checkpoint path, mapping or object) into a detector."""

from __future__ import annotations

import os
from typing import Any, Mapping

from ..simulator import SimulatorParams
from ..validation import ConfigError
from .protocol import check_detector

DETECTOR_NAMES = ("matched_filter", "input_reconstruction", "pretrained")


def make_detector(spec: Any, params: SimulatorParams):
    """Build the detector an environment runs in the loop.

    Parameters
    ----------
    spec : None, str, mapping or detector object
        ``None`` or ``"matched_filter"``: the model-based baseline with default settings;
        ``"input_reconstruction"``: the Kalman input-reconstruction detector;
        ``"pretrained"``: the LeakNet classifier shipped in the package
        (:func:`leakgym.shipped.pretrained_path`).
        A path to a ``.pt`` checkpoint: a trained :class:`leakgym.learned.TorchDetector`.
        A mapping ``{"kind": "matched_filter", ...kwargs}`` or ``{"checkpoint": path, ...}``.
        Any object meeting :class:`~leakgym.detectors.LeakDetector` is used as it is.
    params : SimulatorParams
        The simulation the detector will see (sensor rate, drum, noise).
    """
    if spec == "pretrained":
        from ..shipped import pretrained_path

        try:
            spec = {"checkpoint": os.fspath(pretrained_path("classifier"))}
        except FileNotFoundError as exc:
            raise ConfigError(f"detector='pretrained': {exc}") from None
    elif spec is None or isinstance(spec, str) and spec in DETECTOR_NAMES:
        spec = {"kind": spec or "matched_filter"}
    elif isinstance(spec, (str, os.PathLike)):
        if not os.fspath(spec).endswith(".pt"):
            raise ConfigError(f"detector={spec!r} is neither a detector name {DETECTOR_NAMES} nor a .pt checkpoint")
        spec = {"checkpoint": os.fspath(spec)}
    if isinstance(spec, Mapping):
        options = dict(spec)
        if "checkpoint" in options:
            from ..learned import TorchDetector  # late: it imports torch

            return TorchDetector.from_checkpoint(options.pop("checkpoint"), params=params, **options)
        kind = options.pop("kind", "matched_filter")
        if kind == "matched_filter":
            from .matched_filter import MatchedFilterDetector

            return MatchedFilterDetector(params, **options)
        if kind == "input_reconstruction":
            from ..estimation import InputReconstructor

            return InputReconstructor(params, **options)
        raise ConfigError(f"detector.kind={kind!r} is unknown; valid: {DETECTOR_NAMES} or a checkpoint")
    check_detector(spec)
    return spec
