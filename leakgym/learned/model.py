r"""The leak classifier/regressor: a conditioned 1-D convolutional network with four heads.

Input transform (inside the network, so training and inference cannot disagree)
-------------------------------------------------------------------------------
For a window of forces ``y`` (W, 2), speeds ``v`` (W) and line pressure ``p``:

.. math::

    \sigma = \operatorname{sign}(\bar v), \qquad
    x_c(t) = \sigma\,(y_c(t) - \bar y_c) / s_c, \qquad
    x_3(t) = \sigma\,(v(t) - \bar v) / s_v

Subtracting the window mean makes the network blind to sensor drift and tare offsets (in the
environment the drift random walk reaches several times the noise level over an episode).
Multiplying by ``sign(v)`` undoes the flip of the friction force on reversal (Eq. 2: the
leak torque of Eq. 7 changes sign with the direction of travel, its time course does not),
so one set of weights serves both directions and the angle head estimates ``phi`` directly.
The conditioning vector is ``c = ((|v_bar|, sigma (v_W - v_1), p) - mu) / s``; ``s_c``,
``s_v``, ``mu`` and ``s`` are training-set statistics stored in the model's buffers.

Network
-------
Strided ``Conv1d - BatchNorm - ReLU`` blocks; the first has a stride of 4, a learned
decimation: the drum (resonances near 25 Hz, Table I) passes little above ~100 Hz, so the
1 kHz samples are heavily oversampled, and this keeps the network small enough for 50k+
windows/s on two CPU cores. The features are flattened (the lag is positional) and passed,
with ``c``, through a two-layer MLP to ``z``. The heads read ``[z, c]``:

* ``logit``: leak present;
* ``angle``: ``a = (a_c, a_s) = kappa (cos phi_hat, sin phi_hat)``, read as
  ``phi_hat = atan2(a_s, a_c)`` with concentration ``kappa = |a|``. By the linear model
  (Eq. 19-23) the least-squares torque estimate at a given lag and speed is a *linear*
  function of the window, ``c = K y`` with
  ``phi = atan2(-c_1, c_2)`` (the matched filter's estimate), and shifting the lag shifts
  the template, and the template depends on the (known) speed. So ``a`` has a linear
  template path, a learned matched filter: a linear decimation ``D`` of the two force
  channels (stride 4); a template pair ``T(v) = sum_j h_j(log |v|) T_j`` interpolated
  (hat functions) between learned templates at ``J`` anchor speeds; its correlation with
  ``D x`` at every position ``p``; and attention weights over the positions computed from
  ``z`` (which lag):

  .. math:: a = e^{s} \Big( \sum_p \operatorname{softmax}(w(z))_p\, (T(v) \star D x)_p + a_z(z) \Big),

  with a learned global log-scale ``s`` (so that the concentration ``|a|`` of a clear leak can
  reach its 1e3-1e4 quickly); precise angles then need no precise nonlinear arithmetic;
* ``size``: mean and log-variance of the standardised ``(log |F_z|, log d)``, from
  ``[z, c, log |a|]``: ``c`` carries the pressure (``F_z = mu p A_covered`` of Eq. 1-2 ties
  force, diameter and pressure) and ``|a|`` the amplitude of the torque estimate;
* ``lag``: the event's lag in the window divided by W.

Matched-filter inputs (``ModelParams.mf_inputs``)
-------------------------------------------------
The model can also read the GLRT matched filter's outputs ``m`` of the window
(:mod:`.mf_inputs`: its score, statistics, angle, force and lag), standardised by training
statistics and appended to ``c`` wherever ``c`` enters (the MLP, the heads, the size head),
so the detection head sees the filter's calibrated score. The angle head adds the filter's
estimate in von Mises natural parameters, weighted by a learned per-window gate ``g(z, c, m)``
(one more output of the head map, initialised to 0):

.. math:: a = a_{net} + e^{g}\, T_w\, (\cos\hat\phi_{MF}, \sin\hat\phi_{MF}),

the product of the two likelihoods: ``T_w`` (the filter's noise-normalised statistic at its
best lag) is about the filter's own angle concentration, so at initialisation a clear leak's
angle is the filter's, and the network learns where to trust it and what to correct.

Angle temperature (``ModelParams.angle_temperature``)
-----------------------------------------------------
The gate ``g`` is the only per-window knob on the angle's confidence, and it scales the
filter's term alone. Where the noise is louder than the filter's calibration (``T_w`` inflated
by noise, not signal), the network lowers ``g`` and the net's correction ``a_net`` then sets the
direction: off-distribution (noise 2x, drum 4x, faster speeds) the gate of faint leaks fell
to 0.01-0.07 against 0.8 at the same ``T_w`` on the test split, and their angles were worse
than the filter's own. A second output ``t`` scales the whole vector,

.. math:: a = e^{t} \big( a_{net} + e^{g}\, T_w\, (\cos\hat\phi_{MF}, \sin\hat\phi_{MF}) \big),

so the network can lower its confidence without turning the estimate towards ``a_net``.

Centring (``ModelParams.centring``)
-----------------------------------
The detection head is trained on a wide band of lags, so two or three successive calls of a
leak score alike, and for a faint leak the strongest of them, where its estimates are read,
is often one that holds the leak off-centre. A narrow band fixes that but costs detection (a
leak seen at a lag just outside it is trained as "no leak"). The centring head keeps the two
apart: ``c`` is trained on the windows holding a leak (or on every window, with
``training.centring_windows: all``) to say whether a leak sits at a lag in the narrow band,
and ``log(1 + e^logit) + log sigma(c)`` is about the log-probability of "a leak, centred
here". With ``ModelParams.centring_use: score`` that is the score, and the threshold is fitted
on it. With ``centring_use: selection`` the score stays ``log(1 + e^logit)`` (detection
unchanged), and the centred log-probability is only the *selection* score: of the calls above
the threshold (the environment's alarm) or of a trace's calls (the evaluation), the estimates
are read where it is highest. Folding ``log sigma(c)`` into the score marks down the faint leaks
whose centring is unsure, and the negatives, on which the head is not trained, keep their score:
it cost test ROC-AUC (0.840 against 0.870) and false alarms.

Losses
------
Binary cross-entropy on the logit. On every window holding a leak (at any lag): the von
Mises negative log-likelihood of ``phi`` in its natural parameters ``a = kappa (cos mu, sin mu)``,

.. math:: \ell_\phi = |a| - a \cdot (\cos\phi, \sin\phi) + \log I_0^e(|a|)
          = \kappa (1 - \cos(\mu - \phi)) + \log I_0(\kappa) - \kappa

(``I_0^e`` the scaled Bessel function), smooth and periodic in ``phi``: no seam at
``0 / 2 pi``. Minimised over ``kappa`` it behaves like ``log |mu - phi|``, so clear leaks are
fitted to their own precision instead of being swamped by hopeless faint ones. Then the
Gaussian negative log-likelihood of the standardised sizes and the squared error of the lag
fraction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ..config.checks import Check, ConfigError, checked, each, integer, one_of, require_int, validate
from .mf_inputs import COL_COS, COL_LOG_STAT_WIDE, COL_SIN, N_MF

N_COND = 3  # |v_bar|, signed speed change, pressure
N_INPUT = 3  # two force channels and the speed deviation
LINEAR_CHANNELS = 4  # channels of the linear decimation of the forces (angle path)


def _odd(name: str, value) -> int:
    value = require_int(name, value, minimum=1)
    if value % 2 == 0:
        raise ConfigError(f"{name} must be odd, got {value}")
    return value


@dataclass(frozen=True)
class ModelParams:
    """Architecture of :class:`LeakNet`.

    Parameters
    ----------
    channels : tuple of int
        Output channels of each convolution block.
    kernel_sizes : tuple of int
        Kernel length of each block (odd).
    strides : tuple of int
        Stride of each block.
    hidden : int
        Width of the MLP after the convolutions.
    templates : int
        Anchor speeds ``J`` of the linear angle path's templates (log-spaced).
    template_taps : int
        Length of each template in decimated samples (4 sensor samples each; odd).
    template_speed_range : (float, float)
        Slowest and fastest anchor speed, m/s.
    mf_inputs : bool
        Read the matched filter's per-window outputs (:mod:`.mf_inputs`) as well and learn
        the correction to them (see "Matched-filter inputs" in the module docstring). False
        keeps the architecture (and every checkpoint) of the model without them.
    mf_calibration_samples : int
        Leak-free samples per speed bin that the inputs' matched filter is calibrated on
        (``MatchedFilterDetector.calibration_samples``).
    speed_envelope : bool
        Clamp the conditioning speed ``|v_bar|`` at the fastest training window's (the
        ``speed_max`` buffer). A speed policy may drive faster than the training data's
        speeds (up to ``robot.max_speed``); the MLP and the heads then read the fastest
        trained speed instead of extrapolating, while the convolutions and the template path
        still see the real window and speed. False keeps the checkpoints without it.
    angle_temperature : bool
        Multiply the whole angle vector by a learned per-window ``e^t`` (module docstring,
        "Angle temperature"), so that the network can say "unsure" without changing the
        direction of its estimate. False keeps the checkpoints without it.
    centring : bool
        A fifth head, the logit ``c`` of "the leak in this window is centred" (its lags:
        ``training.centred_lag_range``; its windows: ``training.centring_windows``); the window's score becomes
        ``log(1 + e^logit) + log sigma(c)`` (module docstring, "Centring"), so that of the
        calls holding a leak the centred one scores highest. False keeps the checkpoints
        without it.
    centring_use : {"score", "selection"}
        Where the centring head's ``log sigma(c)`` goes (module docstring, "Centring"):
        ``score`` adds it to the thresholded score (the checkpoints made before this option);
        ``selection`` leaves the score ``log(1 + e^logit)`` and adds it only to the selection
        score, which picks the call whose estimates are read. No effect without ``centring``.
    """

    channels: tuple[int, ...] = checked((24, 32, 48), each(integer(minimum=1)))
    kernel_sizes: tuple[int, ...] = checked((9, 5, 3), each(Check(_odd)))
    strides: tuple[int, ...] = checked((4, 2, 2), each(integer(minimum=1)))
    hidden: int = checked(96, integer(minimum=1))
    templates: int = checked(8, integer(minimum=1))
    template_taps: int = checked(25, Check(_odd))
    template_speed_range: tuple[float, float] = (0.1, 1.3)
    mf_inputs: bool = False
    mf_calibration_samples: int = checked(60_000, integer(minimum=1))
    speed_envelope: bool = False
    angle_temperature: bool = False
    centring: bool = False
    centring_use: str = checked("score", one_of(("score", "selection")))

    @property
    def centring_selects(self) -> bool:
        """Whether the centring head picks the call whose estimates are read, apart from the
        score (``centring`` with ``centring_use: selection``)."""
        return self.centring and self.centring_use == "selection"

    def __post_init__(self) -> None:
        n = len(self.channels)
        if n == 0:
            raise ConfigError("ModelParams.channels must list at least one block")
        for name in ("kernel_sizes", "strides"):
            if len(getattr(self, name)) != n:
                raise ConfigError(
                    f"ModelParams.{name} must have {n} entries (one per block), got {list(getattr(self, name))}"
                )
        validate(self)
        lo, hi = self.template_speed_range
        if not 0.0 < lo < hi:
            raise ConfigError(
                f"ModelParams.template_speed_range must be 0 < low < high, got {list(self.template_speed_range)}"
            )


def conv_length(window: int, params: ModelParams) -> int:
    """Length of the sequence after the convolution blocks."""
    length = window
    for k, s in zip(params.kernel_sizes, params.strides):
        length = (length + 2 * (k // 2) - k) // s + 1
    return length


class _Block(nn.Module):
    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(c_in, c_out, kernel, stride=stride, padding=kernel // 2, bias=False)
        self.norm = nn.BatchNorm1d(c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.norm(self.conv(x)), inplace=True)


class LeakNet(nn.Module):
    """See the module docstring. ``forward(forces, speed, pressure)`` returns a dict of heads.

    Parameters
    ----------
    window_samples : int
    params : ModelParams
    """

    def __init__(self, window_samples: int, params: ModelParams = ModelParams()) -> None:
        super().__init__()
        self.window_samples = require_int("window_samples", window_samples, minimum=1)
        self.params = params
        blocks = []
        c_in = N_INPUT
        for c_out, k, s in zip(params.channels, params.kernel_sizes, params.strides):
            blocks.append(_Block(c_in, c_out, k, s))
            c_in = c_out
        self.blocks = nn.ModuleList(blocks)
        flat = c_in * conv_length(window_samples, params)
        n_cond = N_COND + (N_MF if params.mf_inputs else 0)  # width of c (with the filter's inputs)
        self.mlp = nn.Sequential(
            nn.Linear(flat + n_cond, params.hidden),
            nn.ReLU(inplace=True),
            nn.Linear(params.hidden, params.hidden),
            nn.ReLU(inplace=True),
        )
        # Linear template path: decimation of the forces, then K template pairs at every position.
        self.decimate = nn.Conv1d(2, LINEAR_CHANNELS, 9, stride=4, padding=4, bias=False)
        taps = params.template_taps
        self.templates = nn.Parameter(
            torch.randn(params.templates, 2, LINEAR_CHANNELS, taps) / math.sqrt(LINEAR_CHANNELS * taps)
        )
        lo, hi = params.template_speed_range
        self.register_buffer("anchors", torch.linspace(math.log(lo), math.log(hi), params.templates), persistent=False)
        self.angle_log_scale = nn.Parameter(torch.zeros(()))
        self.positions = (window_samples - 1) // 4 + 1
        # One linear map for the heads on [z, c]: logit | angle (2) | lag | attention logits (P)
        # | with mf_inputs, the gate g of the filter's angle | with angle_temperature, t (both
        # initialised to 0: weight 1).
        self.gate_index = 4 + self.positions if params.mf_inputs else None
        self.temperature_index = 4 + self.positions + int(params.mf_inputs) if params.angle_temperature else None
        outputs = 4 + self.positions + int(params.mf_inputs) + int(params.angle_temperature)
        self.centre_index = outputs if params.centring else None  # | with centring, c
        outputs += int(params.centring)
        self.heads = nn.Linear(params.hidden + n_cond, outputs)
        with torch.no_grad():
            for index in (self.gate_index, self.temperature_index):
                if index is not None:
                    self.heads.weight[index].zero_()
                    self.heads.bias[index].zero_()
        # Size: mean and log-variance of the standardised (log |F_z|, log d), from [z, c, log|a|].
        self.size_head = nn.Linear(params.hidden + n_cond + 1, 4)
        # Normalisation statistics (set from the training data by ``set_normalisation``).
        self.register_buffer("force_scale", torch.ones(2))
        self.register_buffer("speed_scale", torch.ones(1))
        self.register_buffer("cond_mean", torch.zeros(N_COND))
        self.register_buffer("cond_std", torch.ones(N_COND))
        self.register_buffer("size_mean", torch.zeros(2))
        self.register_buffer("size_std", torch.ones(2))
        if params.mf_inputs:
            self.register_buffer("mf_mean", torch.zeros(N_MF))
            self.register_buffer("mf_std", torch.ones(N_MF))
        if params.speed_envelope:
            self.register_buffer("speed_max", torch.full((1,), math.inf))

    # -- normalisation -----------------------------------------------------------------
    @property
    def normalisation_keys(self) -> tuple[str, ...]:
        """The buffers :meth:`set_normalisation` sets (and a checkpoint stores)."""
        return (
            NORMALISATION_KEYS
            + (MF_NORMALISATION_KEYS if self.params.mf_inputs else ())
            + (ENVELOPE_NORMALISATION_KEYS if self.params.speed_envelope else ())
        )

    def set_normalisation(self, stats: Mapping[str, list]) -> None:
        for name in self.normalisation_keys:
            value = torch.as_tensor(stats[name], dtype=torch.float32).reshape(getattr(self, name).shape)
            if not torch.all(torch.isfinite(value)):
                raise ValueError(f"normalisation {name}={value.tolist()} is not finite")
            getattr(self, name).copy_(value)

    def normalisation(self) -> dict[str, list[float]]:
        return {name: getattr(self, name).tolist() for name in self.normalisation_keys}

    # -- forward -----------------------------------------------------------------------
    @staticmethod
    def raw_inputs(forces: torch.Tensor, speed: torch.Tensor, pressure: torch.Tensor):
        """The un-normalised input transform: ``(x (B, 3, W), cond (B, 3))`` (module docstring)."""
        mean_speed = speed.mean(dim=1)
        sign = torch.where(mean_speed < 0, -1.0, 1.0).to(forces.dtype)
        centred = (forces - forces.mean(dim=1, keepdim=True)) * sign[:, None, None]
        dv = (speed - mean_speed[:, None]) * sign[:, None]
        x = torch.cat([centred.transpose(1, 2), dv[:, None, :]], dim=1)
        cond = torch.stack([mean_speed.abs(), sign * (speed[:, -1] - speed[:, 0]), pressure], dim=1)
        return x, cond

    def forward(
        self, forces: torch.Tensor, speed: torch.Tensor, pressure: torch.Tensor, mf: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Heads for windows ``forces`` (B, W, 2) N, ``speed`` (B, W) m/s and ``pressure`` (B,) Pa;
        with ``params.mf_inputs`` also the matched filter's inputs ``mf`` (B, N_MF) of the same
        windows (:class:`.mf_inputs.MatchedFilterInputs`)."""
        x, cond = self.raw_inputs(forces, speed, pressure)
        scale = torch.cat([self.force_scale, self.speed_scale])
        h = x / scale[None, :, None]
        conditioning = cond
        if self.params.speed_envelope:  # read speeds past the training data's as its fastest
            conditioning = torch.cat([torch.minimum(cond[:, :1], self.speed_max), cond[:, 1:]], dim=1)
        c = (conditioning - self.cond_mean) / self.cond_std
        if self.params.mf_inputs:
            if mf is None or mf.shape != (forces.shape[0], N_MF):
                raise ValueError(
                    f"this LeakNet reads the matched filter's inputs: mf must have shape "
                    f"({forces.shape[0]}, {N_MF}), got {None if mf is None else tuple(mf.shape)}"
                )
            c = torch.cat([c, (mf - self.mf_mean) / self.mf_std], dim=1)
        matched = self.matched_filter(self.decimate(h[:, :2]), cond[:, 0])  # linear in the forces
        for block in self.blocks:
            h = block(h)
        z = self.mlp(torch.cat([h.flatten(1), c], dim=1))
        zc = torch.cat([z, c], dim=1)
        out = self.heads(zc)
        attention = torch.softmax(out[:, 4 : 4 + self.positions], dim=1)
        linear = torch.einsum("bop,bp->bo", matched, attention)
        angle = torch.exp(self.angle_log_scale) * (out[:, 1:3] + linear)
        if self.params.mf_inputs:  # + e^g T_w (cos, sin) of the filter's angle
            weight = torch.exp(out[:, self.gate_index].clamp(-12.0, 4.0)) * torch.expm1(
                mf[:, COL_LOG_STAT_WIDE]
            ).clamp_min(0.0)
            angle = angle + weight[:, None] * mf[:, [COL_COS, COL_SIN]]
        if self.params.angle_temperature:  # e^t (a_net + e^g T_w u): confidence without a turn
            angle = angle * torch.exp(out[:, self.temperature_index].clamp(-12.0, 4.0))[:, None]
        kappa = torch.sqrt((angle**2).sum(dim=1, keepdim=True) + 1e-12)
        size = self.size_head(torch.cat([zc, torch.log(kappa)], dim=1))
        heads = {"logit": out[:, 0], "angle": angle, "size": size[:, :2], "size_log_var": size[:, 2:], "lag": out[:, 3]}
        if self.params.centring:
            heads["centre"] = out[:, self.centre_index]
        return heads

    def matched_filter(self, decimated: torch.Tensor, abs_speed: torch.Tensor) -> torch.Tensor:
        """Correlation ``(B, 2, P)`` of the decimated forces with each window's template pair
        ``T(v)``, hat-interpolated in ``log |v|`` between the anchor templates."""
        j = self.anchors.numel()
        if j == 1:
            weights = torch.ones(abs_speed.shape[0], 1, dtype=decimated.dtype, device=decimated.device)
        else:
            step = self.anchors[1] - self.anchors[0]
            position = (torch.log(abs_speed.clamp_min(1e-3)) - self.anchors[0]) / step
            position = position.clamp(0.0, j - 1.0)
            weights = (1.0 - (position[:, None] - torch.arange(j, device=decimated.device)).abs()).clamp_min(0.0)
        # By linearity, correlating with every anchor template and mixing the results equals
        # correlating with the mixed template, and one shared convolution is much cheaper.
        j, _, c, taps = self.templates.shape
        each = F.conv1d(decimated, self.templates.reshape(j * 2, c, taps), padding=taps // 2)
        return torch.einsum("bjop,bj->bop", each.view(-1, j, 2, each.shape[-1]), weights)

    # -- reading the heads -------------------------------------------------------------
    def decode(self, heads: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Physical estimates: probability, phi (rad, [0, 2 pi)), |F_z| (N), diameter (m), lag."""
        angle = heads["angle"]
        size = heads["size"] * self.size_std + self.size_mean
        return {
            "logit": heads["logit"],
            "probability": torch.sigmoid(heads["logit"]),
            "phi": torch.remainder(torch.atan2(angle[:, 1], angle[:, 0]), 2.0 * math.pi),
            "fz": torch.exp(size[:, 0]),
            "diameter": torch.exp(size[:, 1]),
            "phi_concentration": torch.linalg.vector_norm(angle, dim=1),
            "lag": heads["lag"] * self.window_samples,
        }


NORMALISATION_KEYS = ("force_scale", "speed_scale", "cond_mean", "cond_std", "size_mean", "size_std")
MF_NORMALISATION_KEYS = ("mf_mean", "mf_std")  # only with ModelParams.mf_inputs
ENVELOPE_NORMALISATION_KEYS = ("speed_max",)  # only with ModelParams.speed_envelope


def detection_score(logit: torch.Tensor) -> torch.Tensor:
    """The detector score ``log(1 + e^logit) = -log(1 - p)``: positive, monotone in the
    leak probability ``p``, and about the log-likelihood ratio for confident windows."""
    return F.softplus(logit)


def window_scores(heads: Mapping[str, torch.Tensor], centring_use: str = "score") -> tuple[torch.Tensor, torch.Tensor]:
    """``(score, selection)`` of each window: the score a detector thresholds, and the one
    whose maximum picks the call where the estimates are read. Both are :func:`detection_score`
    without a centring head. With one (``ModelParams.centring``), ``log sigma(c)`` is added to
    both (``centring_use="score"``) or to the selection only (``"selection"``)."""
    score = detection_score(heads["logit"])
    if "centre" not in heads:
        return score, score
    centred = score + F.logsigmoid(heads["centre"])
    return (centred, centred) if centring_use == "score" else (score, centred)


def window_score(heads: Mapping[str, torch.Tensor], centring_use: str = "score") -> torch.Tensor:
    """The thresholded score of :func:`window_scores`."""
    return window_scores(heads, centring_use)[0]


# run_model's outputs, in the order of a traced inference graph's (:mod:`.traced`).
OUTPUT_KEYS = ("logit", "probability", "phi", "phi_concentration", "fz", "diameter", "lag", "score", "selection")


def run_model(
    model: LeakNet, forces, speed, pressure, batch_size: int = 4096, mf=None, graph=None
) -> dict[str, "np.ndarray"]:
    """Decoded outputs (see :meth:`LeakNet.decode`) plus ``score`` and ``selection``
    (:func:`window_scores`) for arrays of windows, in
    chunks of ``batch_size`` without gradients, on the model's device; float64 NumPy out.
    ``mf``: the matched filter's inputs (N, N_MF) of the windows, for a model that reads them.
    ``graph``: ``model``'s traced inference (:func:`.traced.trace_inference`), which computes
    the same bits with less overhead per call."""

    forces = torch.as_tensor(np.asarray(forces), dtype=torch.float32)
    speed = torch.as_tensor(np.asarray(speed), dtype=torch.float32)
    pressure = torch.as_tensor(np.asarray(pressure), dtype=torch.float32)
    mf = None if mf is None else torch.as_tensor(np.asarray(mf), dtype=torch.float32)
    device = model.force_scale.device
    outputs: dict[str, list] = {}
    was_training = model.training
    if was_training:  # train() walks every submodule: a fifth of a one-window call
        model.eval()
    try:
        with torch.inference_mode():
            for start in range(0, forces.shape[0], batch_size):
                sl = slice(start, start + batch_size)
                inputs = [forces[sl].to(device), speed[sl].to(device), pressure[sl].to(device)]
                extra = None if mf is None else mf[sl].to(device)
                if graph is not None:
                    decoded = dict(zip(OUTPUT_KEYS, graph(*inputs) if extra is None else graph(*inputs, extra)))
                else:
                    heads = model(*inputs, extra)
                    decoded = model.decode(heads)
                    decoded["score"], decoded["selection"] = window_scores(heads, model.params.centring_use)
                for key, value in decoded.items():
                    outputs.setdefault(key, []).append(value.cpu().numpy())
    finally:
        if was_training:
            model.train(True)
    if not outputs:
        return {key: np.zeros(0) for key in OUTPUT_KEYS}
    return {key: np.concatenate(outputs[key]).astype(np.float64) for key in OUTPUT_KEYS}
