"""Sampled sensor responses of the linear drum (Eq. 19-23) to a leak's tangential-force pulse.

These are the templates of the matched-filter detector. By the linear model, a leak at
angle ``phi`` whose tangential force is ``F_z(t) = a p(t)`` (peak-normalised pulse ``p``,
peak ``a``) drives the torque ``d(t) = a p(t) R [-sin phi, cos phi]`` (Eq. 7), so the two
sensors read

.. math::

    y(t) = c_1 g_1(t) + c_2 g_2(t), \\qquad
    g_1 = h_x * p, \\quad g_2 = h_y * p, \\qquad
    c_1 = -a R \\sin\\phi, \\quad c_2 = a R \\cos\\phi,

where ``h_x`` and ``h_y`` are the two-channel impulse responses of ``(A, B, C)`` to a unit
torque about x and about y. They are computed here by exact (zero-order-hold) discretisation
on a fine grid of ``substeps`` per sensor sample, with the pulse evaluated at the middle of
each fine step, and read at the sensor instants.

The pulse is the leak force law of ``leakgym.physics.contact`` at constant speed ``v``: the
band centre passes the hole at ``t = 0``, so ``offset = v t`` and

.. math:: p(t) = \\operatorname{sign}(v)\\, F_n(v t; v, d) / \\max_t F_n,

with the approach suction of ``ContactParams`` included. The seal efficiency and the
pressure only scale ``F_n`` and drop out of the normalisation; the nominal hole diameter
``d`` sets the shape (contact lasts about ``(l_c + d) / |v|``). Reversing flips the sign of
``p`` and leaves its time course unchanged, so responses are computed for ``|v|``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from ..physics.contact import feature_reach, leak_normal_force
from ..physics.drum_params import DrumParams
from ..physics.linear import linear_model
from ..physics.model_params import ContactParams


def zoh_discretise(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``(A_d, B_d)`` of ``xdot = A x + B u`` over ``dt``.

    .. math:: \\exp\\left(\\begin{bmatrix} A & B \\\\ 0 & 0 \\end{bmatrix} dt\\right)
              = \\begin{bmatrix} A_d & B_d \\\\ 0 & I \\end{bmatrix}
    """
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    full = scipy.linalg.expm(block * dt)
    return full[:n, :n], full[:n, n:]


def fine_impulse_response(drum: DrumParams, dt: float, steps: int) -> np.ndarray:
    """Markov parameters ``H_i = C A_d^{i-1} B_d`` (``H_0 = 0``) of the ZOH model, (steps, 2, 2).

    ``H[i, :, j]`` is the two-sensor output ``i`` fine steps after a unit torque about axis
    ``j`` (x, y) held over one fine step of length ``dt``.
    """
    a, b, c = linear_model(drum)
    ad, bd = zoh_discretise(a, b, dt)
    out = np.zeros((steps, c.shape[0], b.shape[1]))
    state = bd.copy()
    for i in range(1, steps):
        out[i] = c @ state
        state = ad @ state
    return out


def leak_pulse(time: np.ndarray, speed: float, contact: ContactParams, diameter: float) -> np.ndarray:
    """Peak-normalised tangential-force pulse ``p(t)`` of a leak passed at ``t = 0`` (signed)."""
    normal = leak_normal_force(
        speed * np.asarray(time, dtype=np.float64), speed, diameter, 1.0, *contact.leak_force_args()
    )
    # The kernel drops a feature beyond its reach (``contact.feature_reach``); so does p.
    normal = np.where(np.abs(speed * np.asarray(time)) < pulse_reach(contact, diameter), normal, 0.0)
    peak = float(np.max(normal))
    return math.copysign(1.0, speed) * normal / peak


def pulse_reach(contact: ContactParams, diameter: float) -> float:
    """Largest band-centre offset (m) at which the leak still pushes on the membrane."""
    return float(feature_reach(np.asarray(1), diameter, contact.band_length, contact.approach_length))


def event_responses(
    drum: DrumParams,
    contact: ContactParams,
    sample_period: float,
    speeds: np.ndarray,
    half_length: int,
    diameter: float = 2e-3,
    substeps: int = 8,
) -> np.ndarray:
    """Sensor responses to a unit-peak leak pulse passed at sample 0, per speed.

    Parameters
    ----------
    drum : DrumParams
        Linear model source (Eq. 21-23) and the lever arm ``R`` (not applied: the responses
        are per unit torque).
    contact : ContactParams
        Force law of the pulse.
    sample_period : float
        Sensor period ``T_s``, s.
    speeds : (B,) float
        Positive speeds, m/s.
    half_length : int
        Responses are returned at samples ``k = -half_length .. half_length``.
    diameter : float
        Nominal hole diameter of the pulse shape, m.
    substeps : int
        Fine steps per sensor sample.

    Returns
    -------
    (B, 2 * half_length + 1, 2, 2) float64
        ``out[b, k + half_length, channel, axis]``: sensor ``channel`` at sample ``k`` for a
        pulse ``p`` of torque about ``axis`` (0: x, 1: y), i.e. ``g_1`` and ``g_2`` above.
    """
    speeds = np.asarray(speeds, dtype=np.float64)
    if np.any(speeds <= 0.0):
        raise ValueError(f"speeds must be positive, got {speeds}")
    h = sample_period / substeps
    reach = pulse_reach(contact, diameter)
    # Samples before the event at which the pulse is already non-zero, per speed.
    lead = np.ceil(reach / (speeds * sample_period)).astype(np.int64) + 1
    total = int(lead.max()) + half_length + 1  # sensor samples from the start of the slowest pulse
    kernel = fine_impulse_response(drum, h, total * substeps + 1)
    out = np.zeros((speeds.size, 2 * half_length + 1, 2, 2))
    for i, v in enumerate(speeds):
        start = int(lead[i])  # the fine grid starts ``start`` samples before the event
        n_fine = (start + half_length) * substeps + 1
        mid = (np.arange(n_fine) + 0.5) * h - start * sample_period
        pulse = leak_pulse(mid, float(v), contact, diameter)
        # y_n = sum_j H_{n-j} u_j on the fine grid (FFT convolution); keep the sensor instants.
        n_fft = 1 << int(np.ceil(np.log2(2 * n_fine)))
        spectrum = np.fft.rfft(kernel[:n_fine], n=n_fft, axis=0) * np.fft.rfft(pulse, n=n_fft)[:, None, None]
        response = np.fft.irfft(spectrum, n=n_fft, axis=0)[:n_fine]  # (n_fine, channel, axis)
        sampled = response[::substeps]  # sample k - start, k = 0 .. start + half_length
        k = np.arange(-half_length, half_length + 1)
        valid = k + start >= 0
        out[i, valid] = sampled[k[valid] + start]
    return out
