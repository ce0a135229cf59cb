"""``TorchDetector``: a trained LeakNet checkpoint behind the environment's detector protocol.

It meets :class:`leakgym.detectors.LeakDetector`, so it plugs into every ``PipeInspection-vN``
with one argument (``gym.make("leakgym/PipeInspection-v4", detector="runs/x/best.pt")`` or
``detector={"checkpoint": ..., "threshold": ...}``) and scores the whole batch of a vector
env in one forward pass.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import torch

from ..config.checks import ConfigError, require_finite, require_int, require_nonnegative, require_positive
from ..detectors.ml_refine import MLRefiner
from ..detectors.protocol import DetectorOutput
from ..io.errors import CheckpointError
from ..threads import single_threaded_torch
from .calibration import interval_half_width
from .checkpoint import load_model
from .compiled import CompiledLeakNet
from .invariance import ROW_BLOCK, pad_rows, row_invariant_model
from .mf_inputs import MatchedFilterInputs
from .model import LeakNet, run_model
from .traced import trace_inference


FORWARD_OPTIONS = ("compiled", "eager")


class TorchDetector:
    """A learned leak detector.

    Parameters
    ----------
    model : LeakNet
        In eval mode, with its normalisation buffers set.
    threshold : float
        Alarm when ``score >= threshold``; the score is ``softplus(logit) = -log(1 - p)``.
    sample_rate_hz : float
        Sensor rate the model was trained at.
    device : str
        Torch device of the forward pass.
    batch_size : int
        Windows per forward pass (larger batches are split).
    info : dict, optional
        What the checkpoint says about itself (config, dataset, metrics).
    phi_concentration_scale : float
        Temperature ``tau`` of the angle head's concentration, fitted on validation
        (:mod:`.calibration`); 1 for checkpoints without one.
    phi_concentration_power : float
        Exponent ``beta`` of the power-law calibration ``tau kappa^beta``
        (``training.angle_calibration: power``); 1 (plain temperature) for checkpoints
        without one.
    standstill_speed : float
        A window in which ``|v|`` falls below this (m/s) at any sample scores 0, as in the
        matched filter: around a stop or a reversal friction has not saturated, the leak
        pulse is not formed, and the drum's response to the friction flip is what a network
        would otherwise score (the reversals of a speed policy). Training writes ``2 v_eps``
        (``contact.smoothing_speed``) into the checkpoint; 0 (off) for checkpoints without it.
    mf_inputs : MatchedFilterInputs, optional
        The matched filter whose outputs the model reads (required for a model built with
        ``ModelParams.mf_inputs``; :meth:`from_checkpoint` rebuilds the training one).
    refiner : MLRefiner, optional
        If given, ``phi``, ``fz`` and ``lag`` of windows scoring at or above the threshold are
        refitted by this local maximum-likelihood fit (:mod:`leakgym.detectors.ml_refine`),
        started from the network's lag; the score, diameter and angle interval stay the
        network's. Default None: the network's estimates.
    refine_threshold : float, optional
        Score from which windows are refitted (default: ``threshold``). Each refit costs about
        a millisecond, so a low level slows scoring wherever many windows reach it.
    batch_invariant : bool
        Give each window the bits it has in any batch (:mod:`.invariance`: padded batches,
        aligned ``Linear`` inputs, and batch-invariant matched-filter inputs), as the
        environments of ``episode.batch_invariant`` (v2 and later) need; the values are the
        same up to rounding. Default False: the bits of earlier versions.
    traced : bool
        With ``forward="eager"``, score through the model's traced inference graph
        (:mod:`.traced`): the same operations and bits with about 0.5 ms less overhead a
        call, checked against the eager model when it is built on the first call. Default
        True; False scores through the interpreter.
    forward : {"compiled", "eager"}, optional
        How the network runs. ``"compiled"`` (the default on a CPU device): one compiled
        pass over the windows (:mod:`.compiled`), in float64 from the model's float32
        weights, so the outputs differ from the eager model's by its float32 rounding (about
        1e-6); each window's bits do not depend on the batch, so ``batch_invariant`` needs
        no padding of the batch for the network. ``"eager"`` (the default on other devices):
        torch, with the bits of earlier versions.

    Attributes
    ----------
    window_samples : int
    threshold : float
    """

    def __init__(
        self,
        model: LeakNet,
        threshold: float,
        sample_rate_hz: float,
        device: str = "cpu",
        batch_size: int = 2048,
        info: dict[str, Any] | None = None,
        phi_concentration_scale: float = 1.0,
        standstill_speed: float = 0.0,
        mf_inputs: MatchedFilterInputs | None = None,
        refiner: MLRefiner | None = None,
        refine_threshold: float | None = None,
        phi_concentration_power: float = 1.0,
        batch_invariant: bool = False,
        traced: bool = True,
        forward: str | None = None,
    ) -> None:
        for name, flag in (("batch_invariant", batch_invariant), ("traced", traced)):
            if not isinstance(flag, bool):
                raise ConfigError(f"TorchDetector.{name} must be true or false, got {flag!r}")
        if forward is not None and forward not in FORWARD_OPTIONS:
            raise ConfigError(f"TorchDetector.forward must be one of {FORWARD_OPTIONS} or None, got {forward!r}")
        self.batch_invariant = batch_invariant
        self.traced = traced
        self._graph, self._graph_built = None, False
        self.threshold = require_finite("TorchDetector.threshold", threshold)
        self.phi_concentration_scale = require_positive(
            "TorchDetector.phi_concentration_scale", phi_concentration_scale
        )
        self.phi_concentration_power = require_positive(
            "TorchDetector.phi_concentration_power", phi_concentration_power
        )
        self.standstill_speed = require_nonnegative("TorchDetector.standstill_speed", standstill_speed)
        self.window_samples = int(model.window_samples)
        self.sample_rate_hz = float(sample_rate_hz)
        self.batch_size = require_int("TorchDetector.batch_size", batch_size, minimum=1)
        try:
            self.device = torch.device(device)
        except (RuntimeError, TypeError) as exc:
            raise ConfigError(f"TorchDetector.device={device!r} is not a torch device: {exc}") from None
        self.model = model.to(self.device).eval()
        if forward is None:
            forward = "compiled" if self.device.type == "cpu" else "eager"
        elif forward == "compiled" and self.device.type != "cpu":
            raise ConfigError(f"TorchDetector.forward='compiled' runs on the CPU, not on device={device!r}")
        self.forward = forward
        # The compiled pass reads the weights once, here (a checkpoint's weights do not change).
        self._compiled = CompiledLeakNet(self.model) if forward == "compiled" else None
        # The network that scores: the model itself, or its row-invariant twin (same weights).
        self._scoring_model = row_invariant_model(self.model) if batch_invariant else self.model
        if batch_invariant and self.batch_size % ROW_BLOCK:
            self.batch_size = max(ROW_BLOCK, self.batch_size - self.batch_size % ROW_BLOCK)
        if model.params.mf_inputs and mf_inputs is None:
            raise ConfigError("this LeakNet reads the matched filter's outputs: pass mf_inputs")
        if mf_inputs is not None and mf_inputs.detector.batch_invariant != batch_invariant:
            raise ConfigError(
                f"mf_inputs.batch_invariant={mf_inputs.detector.batch_invariant} differs from "
                f"TorchDetector.batch_invariant={batch_invariant}"
            )
        if mf_inputs is not None and mf_inputs.window_samples != self.window_samples:
            raise ConfigError(
                f"mf_inputs.window_samples={mf_inputs.window_samples} differs from the model's {self.window_samples}"
            )
        self.mf_inputs = mf_inputs if model.params.mf_inputs else None
        if refiner is not None and refiner.window_samples != self.window_samples:
            raise ConfigError(
                f"refiner.window_samples={refiner.window_samples} differs from the model's {self.window_samples}"
            )
        self.refiner = refiner
        self.refine_threshold = (
            self.threshold
            if refine_threshold is None
            else require_finite("TorchDetector.refine_threshold", refine_threshold)
        )
        self.info = dict(info or {})

    @property
    def implementation(self) -> dict[str, Any]:
        """The options that change the outputs' rounding, not their meaning (for run metadata):
        ``forward`` and ``batch_invariant``."""
        return {"forward": self.forward, "batch_invariant": self.batch_invariant}

    def __getstate__(self) -> dict:
        # A traced graph does not pickle; the copy traces its own on its first call.
        state = dict(self.__dict__)
        state["_graph"], state["_graph_built"] = None, False
        return state

    def inference_graph(self):
        """The scoring model's traced inference (:func:`.traced.trace_inference`), built on
        first use; None when ``traced`` is off or the graph could not be built or checked
        (the eager model then scores, with the same bits)."""
        if not self.traced:
            return None
        if not self._graph_built:
            if self._scoring_model.training:  # traced in eval mode only; run_model evaluates eagerly
                return None
            self._graph, self._graph_built = trace_inference(self._scoring_model), True
        return self._graph

    @classmethod
    def from_checkpoint(
        cls,
        path: str | os.PathLike,
        params=None,
        threshold: float | None = None,
        device: str = "cpu",
        batch_size: int = 2048,
        standstill_speed: float | None = None,
        refine_ml: bool = False,
        refine_threshold: float | None = None,
        refine_search: float = 4.0,
        batch_invariant: bool = False,
        traced: bool = True,
        forward: str | None = None,
    ) -> TorchDetector:
        """Load ``path`` (a ``best.pt``) with ``torch.load(weights_only=True)``.

        Parameters
        ----------
        path : path
        params : SimulatorParams, optional
            The simulation the detector will run in; its sensor rate must be the training one.
        threshold : float, optional
            Overrides the checkpoint's threshold (set on validation negatives).
        device, batch_size
            As for the constructor.
        standstill_speed : float, optional
            Overrides the checkpoint's (see the constructor).
        refine_ml : bool
            Refit the estimates of windows above the threshold (the constructor's ``refiner``),
            on the drum and contact law of ``params`` (else of the checkpoint's matched filter).
        refine_threshold : float, optional
            As for the constructor.
        refine_search : float
            Samples searched on each side of the network's lag; the refit also scans the
            whole window (``MLRefiner(scan_window=True)``): the network's lag is coarser than
            the matched filter's, and a fit started a pulse-width off can lock onto the
            opposite-sign lobe.
        batch_invariant, traced, forward
            As for the constructor (an environment's ``detector={"kind": "pretrained",
            "forward": "eager"}`` scores through torch, with the bits of earlier versions).
        """
        model, data = load_model(path)
        stored = data["detector"]
        rate = float(stored["sample_rate_hz"])
        if params is not None and not math.isclose(params.timing.sample_rate_hz, rate):
            raise ConfigError(
                f"checkpoint {os.fspath(path)!r} was trained at {rate} Hz but the simulation samples "
                f"at timing.sample_rate_hz={params.timing.sample_rate_hz}"
            )
        if threshold is None:
            threshold = float(stored["threshold"])
            if not math.isfinite(threshold):
                raise CheckpointError(
                    f"checkpoint {os.fspath(path)!r} has no alarm threshold (last.pt holds the "
                    "training state); use best.pt or pass threshold="
                )
        info = {key: data.get(key) for key in ("config", "dataset", "metrics", "detector")}
        info["path"] = os.fspath(path)
        scale = stored.get("phi_concentration_scale", 1.0)
        power = stored.get("phi_concentration_power", 1.0)
        for name, value in (("phi_concentration_scale", scale), ("phi_concentration_power", power)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise CheckpointError(
                    f"checkpoint {os.fspath(path)!r}: detector.{name}={value!r} is not a positive number"
                )
        if standstill_speed is None:
            standstill_speed = stored.get("standstill_speed", 0.0)
            if not (
                isinstance(standstill_speed, (int, float)) and math.isfinite(standstill_speed) and standstill_speed >= 0
            ):
                raise CheckpointError(
                    f"checkpoint {os.fspath(path)!r}: detector.standstill_speed="
                    f"{standstill_speed!r} is not a non-negative number"
                )
        mf_inputs = None
        if model.params.mf_inputs:
            # The filter calibrated on the training data's simulation: the inputs it was trained on.
            try:
                mf_inputs = MatchedFilterInputs.from_spec(stored["matched_filter"], batch_invariant=batch_invariant)
            except (KeyError, TypeError, ValueError, ConfigError) as exc:
                raise CheckpointError(
                    f"checkpoint {os.fspath(path)!r}: its model reads the matched filter's "
                    f"outputs but detector.matched_filter is unusable ({exc})"
                ) from None
        refiner = None
        if refine_ml:
            base = params if params is not None else (mf_inputs.params if mf_inputs is not None else None)
            if base is None:
                raise ConfigError(
                    "TorchDetector.from_checkpoint(refine_ml=True) needs params (the simulation "
                    "whose drum model the refit uses)"
                )
            refiner = MLRefiner(base, model.window_samples, search=refine_search, scan_window=True)
        return cls(
            model,
            threshold,
            rate,
            device=device,
            batch_size=batch_size,
            info=info,
            phi_concentration_scale=float(scale),
            standstill_speed=float(standstill_speed),
            mf_inputs=mf_inputs,
            refiner=refiner,
            refine_threshold=refine_threshold,
            phi_concentration_power=float(power),
            batch_invariant=batch_invariant,
            traced=traced,
            forward=forward,
        )

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(window_samples={self.window_samples}, threshold={self.threshold:.4g}, "
            f"forward={self.forward!r}, path={self.info.get('path')!r})"
        )

    def _check(self, forces, speed, pressure):
        forces = np.asarray(forces)
        w = self.window_samples
        if forces.ndim != 3 or forces.shape[1:] != (w, 2):
            raise ValueError(f"forces must have shape (N, {w}, 2), got {forces.shape}")
        n = forces.shape[0]
        speed = np.asarray(speed)
        if speed.shape != (n, w):
            raise ValueError(f"speed must have shape ({n}, {w}), got {speed.shape}")
        pressure = np.asarray(pressure)
        if pressure.shape != (n,):
            raise ValueError(f"pressure must have shape ({n},), got {pressure.shape}")
        return forces, speed, pressure

    def _network(self, forces, speed, pressure) -> dict[str, np.ndarray]:
        """``run_model``'s outputs of checked windows (the network alone), on the scoring path."""
        mf = None if self.mf_inputs is None else self.mf_inputs(forces, speed)
        n = forces.shape[0]
        if self._compiled is not None:  # its rows are batch-invariant as they are
            return self._compiled(forces, speed, pressure, mf)
        inputs = (forces, speed, pressure, mf)
        if self.batch_invariant and n:
            inputs = tuple(None if x is None else pad_rows(x) for x in inputs)
        # Small batches on one torch thread (the same bits, see ``single_threaded_torch``).
        with single_threaded_torch(min(inputs[0].shape[0], self.batch_size)):
            out = run_model(
                self._scoring_model, *inputs[:3], self.batch_size, mf=inputs[3], graph=self.inference_graph()
            )
        if out["score"].shape[0] != n:
            out = {key: value[:n] for key, value in out.items()}
        return out

    def _scored(self, forces, speed, pressure) -> dict[str, np.ndarray]:
        """The network's outputs with the standstill rule and the refit applied (not the
        angle's calibrated concentration)."""
        out = self._network(forces, speed, pressure)
        centring = out["selection"] - out["score"]  # log sigma(c) where it selects only, else 0
        if self.standstill_speed > 0.0 and out["score"].size:
            out["score"][np.abs(speed).min(axis=1) < self.standstill_speed] = 0.0
        out["selection"] = out["score"] + centring
        if self.refiner is not None:
            strong = np.flatnonzero(out["score"] >= self.refine_threshold)
            if strong.size:
                ml = self.refiner(forces[strong], speed[strong], out["lag"][strong])
                out["phi"][strong], out["fz"][strong], out["lag"][strong] = ml["phi"], ml["size"], ml["lag"]
        return out

    def predict(self, forces, speed, pressure) -> dict[str, np.ndarray]:
        """All outputs: ``score``, ``probability``, ``logit``, ``phi`` (rad), ``fz`` (N),
        ``diameter`` (m), ``lag`` (samples, fractional), the calibrated ``phi_concentration``
        and ``phi_half_width_90`` (rad: ``phi`` +- it is the 90 % interval), and ``selection``
        (the score plus, with ``ModelParams.centring_use: selection``, the centring head's
        ``log sigma(c)``: of a trace's calls, or of those above the threshold, the estimates are
        read where it is highest), each (N,) float64."""
        out = self._scored(*self._check(forces, speed, pressure))
        kappa = out["phi_concentration"]
        if self.phi_concentration_power != 1.0:
            kappa = np.power(kappa, self.phi_concentration_power)
        out["phi_concentration"] = kappa * self.phi_concentration_scale
        out["phi_half_width_90"] = interval_half_width(out["phi_concentration"], 0.9)
        return out

    def score_windows(self, forces, speed, pressure) -> DetectorOutput:
        """The detector protocol: score, phi, size (peak ``|F_z|``, N) and lag per window."""
        out = self._scored(*self._check(forces, speed, pressure))
        lag = np.clip(np.rint(out["lag"]), 0, self.window_samples - 1).astype(np.int64)
        return DetectorOutput(
            score=out["score"],
            phi=out["phi"],
            size=out["fz"],
            lag=lag,
            selection=out["selection"] if self.model.params.centring_selects else None,
        )
