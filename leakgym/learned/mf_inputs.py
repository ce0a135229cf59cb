r"""The matched filter's per-window outputs as extra inputs of LeakNet (``model.mf_inputs``).

The GLRT matched filter (:mod:`leakgym.detectors.matched_filter`) is the efficient estimator
where the linear drum model holds. A LeakNet built with ``ModelParams.mf_inputs`` reads its
outputs beside the raw window and learns the correction (:mod:`.model`), so where the linear
model holds it starts at the filter's accuracy. Per window, with the bank's speed bin ``b``:

* ``score``: the filter's calibrated detection score on its band of lags (0 where the window
  touches a standstill), exactly as the detector reports it;
* ``log1p(T_band)``: the noise-normalised GLRT statistic ``T / rho_b(|v|)`` of the band;
* ``log1p(T_wide)``, ``cos phi_w``, ``sin phi_w``, ``log(|F_z|_w)``, ``lag_w / W``: the
  statistic, angle, peak force and lag at the best lag of the filter's wider search (the band
  and a control step on each side, :meth:`FilterBank.refine` without the censored refit of
  clipped readings), which is where the filter takes the estimates of strong windows from.

``T_wide`` is about the concentration of the filter's angle: with ``c_hat ~ N(c, F^{-1})``
and a near-isotropic ``F`` the angle error has variance ``1 / T``, so ``T_wide (cos phi_w,
sin phi_w)`` is the filter's estimate in the natural parameters of a von Mises, the form of
LeakNet's angle head.

The features are computed from the checkpoint's own filter, calibrated on the training
data's simulator settings (stored in the checkpoint), so the environment sees the inputs the
network was trained on. Cost: one matrix product per speed bin present (the band's lags are
part of the wider search's), no refit.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..simulator import SimulatorParams
from ..threads import single_threaded_blas
from ..config.build import from_dict, to_dict
from ..detectors.matched_filter import MatchedFilterDetector

MF_FEATURES = ("score", "log_stat_band", "log_stat_wide", "cos_phi", "sin_phi", "log_fz", "lag_fraction")
N_MF = len(MF_FEATURES)
COL_SCORE, COL_LOG_STAT_WIDE, COL_COS, COL_SIN = 0, 2, 3, 4
_FZ_FLOOR = 1e-3  # N, inside the log


class MatchedFilterInputs:
    """Computes the ``(N, N_MF)`` matched-filter inputs of windows (see the module docstring).

    Parameters
    ----------
    params : SimulatorParams
        The simulation the filter is calibrated for (the training data's).
    window_samples : int
    calibration_samples : int
        Leak-free samples per speed bin of the filter's calibration.
    """

    def __init__(
        self,
        params: SimulatorParams,
        window_samples: int,
        calibration_samples: int = 60_000,
        batch_invariant: bool = False,
    ) -> None:

        self.params = params
        self.window_samples = int(window_samples)
        self.calibration_samples = int(calibration_samples)
        self.detector = MatchedFilterDetector(
            params,
            window_samples=self.window_samples,
            calibration_samples=self.calibration_samples,
            batch_invariant=batch_invariant,
        )

    def spec(self) -> dict[str, Any]:
        """What a checkpoint stores to rebuild the same inputs (:meth:`from_spec`)."""
        return {
            "params": to_dict(self.params),
            "window_samples": self.window_samples,
            "calibration_samples": self.calibration_samples,
            "features": list(MF_FEATURES),
        }

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], batch_invariant: bool = False) -> "MatchedFilterInputs":
        """The inputs :meth:`spec` describes; ``batch_invariant`` as for the matched filter
        (the same values; each row's bits as in any batch)."""
        if list(spec.get("features", [])) != list(MF_FEATURES):
            raise ValueError(
                f"matched-filter inputs {spec.get('features')} differ from this version's {list(MF_FEATURES)}"
            )
        return cls(
            from_dict(SimulatorParams, spec["params"], prefix="matched_filter.params."),
            int(spec["window_samples"]),
            int(spec.get("calibration_samples", 60_000)),
            batch_invariant=batch_invariant,
        )

    def __call__(self, forces, speed) -> np.ndarray:
        """Inputs ``(N, N_MF)`` float32 for ``forces`` (N, W, 2) N and ``speed`` (N, W) m/s."""
        forces = np.asarray(forces, dtype=np.float64)
        speed = np.asarray(speed, dtype=np.float64)
        n, w = forces.shape[0], self.window_samples
        if forces.shape[1:] != (w, 2) or speed.shape != (n, w):
            raise ValueError(f"forces must be (N, {w}, 2) and speed (N, {w}), got {forces.shape}, {speed.shape}")
        out = np.zeros((n, N_MF), dtype=np.float32)
        if n == 0:
            return out
        bank, det = self.detector.bank, self.detector
        speed_abs = np.abs(speed)
        # As MatchedFilterDetector.analyse: the bins, noise scale and travel term in compiled passes.
        bins, sign, _, logs = bank.speed_bins(speed, speed_abs.max(axis=1))
        y = forces.reshape(n, 2 * w)
        with single_threaded_blas(n, always=self.detector.batch_invariant):
            (raw, _, _), (raw_wide, c, k) = bank.band_and_wide_statistics(y, bins)
        factor = bank.noise_factors(bins, logs)
        stat, score = bank.band_score(raw, factor, bins, logs, speed_abs.min(axis=1), det.standstill_speed)
        stat_wide = raw_wide * factor
        c = c * sign[:, None]  # the bank's templates are for travel in +z
        phi = np.arctan2(-c[:, 0], c[:, 1])
        out[:, 0] = score
        out[:, 1] = np.log1p(stat)
        out[:, 2] = np.log1p(stat_wide)
        out[:, 3] = np.cos(phi)
        out[:, 4] = np.sin(phi)
        out[:, 5] = np.log(np.hypot(c[:, 0], c[:, 1]) / bank.lever_arm + _FZ_FLOOR)
        out[:, 6] = (bank.wide_start[bins] + k) / w
        return out
