"""Column layouts shared by the compiled kernels: robot state, per-sample outputs, noise streams.

``kernel.py`` (robot by robot) and ``lanes.py`` (robots innermost) read and write the same
arrays, and the simulator and the environments read them, so the columns live here, below all
of them.
"""

from __future__ import annotations

import numpy as np

# Columns of the per-detector robot/noise state. The v1 effects add the Dahl presliding
# state, the FSR hysteresis states and the sensors' last total forces. With the spatial
# roughness model, R_ROUGH_X/Y hold the unit-variance wall field instead of the torque.
(
    R_POSITION,
    R_SPEED,
    R_VIB_PHASE,
    R_ROUGH_X,
    R_ROUGH_Y,
    R_DRIFT_1,
    R_DRIFT_2,
    R_PRESLIDE,
    R_HYST_1,
    R_HYST_2,
    R_FORCE_1,
    R_FORCE_2,
) = range(12)
ROBOT_STATE_SIZE = 12
# Columns of the per-sample outputs.
K_POSITION, K_SPEED = 0, 1
T_LEAK_FZ, T_OTHER_FZ = 0, 1
# Noise streams of the counter-based generator.
STREAM_ROUGH = np.uint64(1)
STREAM_WHITE = np.uint64(2)
STREAM_DRIFT = np.uint64(3)
STREAM_STICK = np.uint64(4)
# Columns of ``_kernel_common.call_normals``: the pair of normals of each noise stream.
N_ROUGH, N_STICK, N_DRIFT, N_WHITE = 0, 2, 4, 6
