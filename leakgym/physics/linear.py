"""Linearised drum model (paper Eq. 14-23) and its system-theoretic analysis (Eq. 19-28).

The model is ``xdot = A x + B d``, ``y = C x`` (Eq. 19-20) with ``x = [theta, theta_dot, psi,
psi_dot]`` and ``d = [M_x, M_y]``. A, B and C are built from the per-spring sums for any
geometry, not only the symmetric layout of Eq. 24.
"""

from __future__ import annotations

import math

import numpy as np

from .drum_params import DrumParams


def linear_model(params: DrumParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-space matrices ``(A, B, C)`` of Eq. 21-23 about ``theta = psi = 0``.

    .. math::

        A = \\begin{bmatrix} 0 & 1 & 0 & 0 \\\\
            -K_{ss}/I_{xx} & -(B_{ss}+c_\\theta)/I_{xx} & K_{sc}/I_{xx} & B_{sc}/I_{xx} \\\\
            0 & 0 & 0 & 1 \\\\
            K_{sc}/I_{yy} & B_{sc}/I_{yy} & -K_{cc}/I_{yy} & -(B_{cc}+c_\\psi)/I_{yy}
            \\end{bmatrix},\\;
        B = \\begin{bmatrix} 0 & 0 \\\\ 1/I_{xx} & 0 \\\\ 0 & 0 \\\\ 0 & 1/I_{yy} \\end{bmatrix},\\;
        C = k r \\begin{bmatrix} s_\\alpha & 0 & -c_\\alpha & 0 \\\\
                                s_\\beta & 0 & -c_\\beta & 0 \\end{bmatrix}

    The bearing terms ``c_theta, c_psi`` are zero in the paper and extend Eq. 21.
    """
    ixx, iyy = params.inertia_xx, params.inertia_yy
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 3] = 1.0
    a[1] = [-params.k_ss / ixx, -(params.b_ss + params.bearing_damping_theta) / ixx,
            params.k_sc / ixx, params.b_sc / ixx]
    a[3] = [params.k_sc / iyy, params.b_sc / iyy,
            -params.k_cc / iyy, -(params.b_cc + params.bearing_damping_psi) / iyy]
    b = np.zeros((4, 2))
    b[1, 0], b[3, 1] = 1.0 / ixx, 1.0 / iyy
    gain = params.sensor_stiffness * params.sensor_radius
    c = np.array([
        [gain * math.sin(angle), 0.0, -gain * math.cos(angle), 0.0]
        for angle in params.sensor_angles_rad
    ])
    return a, b, c


def controllability_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Kalman controllability matrix ``[B, AB, ..., A^{n-1} B]``."""
    blocks, block = [], b
    for _ in range(a.shape[0]):
        blocks.append(block)
        block = a @ block
    return np.hstack(blocks)


def observability_matrix(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Kalman observability matrix ``[C; CA; ...; CA^{n-1}]``."""
    return controllability_matrix(a.T, c.T).T


def _full_rank(matrix: np.ndarray, n: int) -> bool:
    # Scale-aware tolerance: the matrix mixes 1/I (~1e4) with k r (~26) entries.
    scaled = matrix / np.maximum(np.abs(matrix).max(axis=1, keepdims=True), 1e-300)
    return int(np.linalg.matrix_rank(scaled, tol=1e-9)) == n


def is_controllable(a: np.ndarray, b: np.ndarray) -> bool:
    """Kalman rank test: ``rank [B, AB, ...] = n``."""
    return _full_rank(controllability_matrix(a, b), a.shape[0])


def is_observable(a: np.ndarray, c: np.ndarray) -> bool:
    """Kalman rank test: ``rank [C; CA; ...] = n``."""
    return _full_rank(observability_matrix(a, c).T, a.shape[0])


def is_input_observable(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray | None = None) -> bool:
    """Left invertibility of ``G(s) = C (sI - A)^{-1} B + D`` (Hou & Patton 1998).

    The input ``d(t)`` can be reconstructed from ``y(t)`` iff ``G(s)`` has full column normal
    rank, i.e. the Rosenbrock matrix ``[[A - sI, B], [C, D]]`` has rank ``n + m`` at a generic
    ``s``. Evaluated at a few fixed complex points away from the poles.
    """
    n, m = b.shape
    d = np.zeros((c.shape[0], m)) if d is None else d
    scale = max(1.0, float(np.sqrt(np.abs(np.linalg.eigvals(a)).max())))
    for s in (0.37 + 1.13j, -0.71 + 0.29j, 1.9 - 0.6j):
        s = s * scale**2
        top = np.hstack([a - s * np.eye(n), b])
        bottom = np.hstack([c, d]).astype(complex)
        rosenbrock = np.vstack([top, bottom])
        scaled = rosenbrock / np.abs(rosenbrock).max(axis=1, keepdims=True)
        if np.linalg.matrix_rank(scaled, tol=1e-9) == n + m:
            return True
    return False
