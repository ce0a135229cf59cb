"""The episode state of N inspection robots: one dataclass of batched arrays, row per robot.

Each field declares its shape, dtype and fresh value once, in its ``metadata``; building a
state and resetting rows of it both walk :func:`dataclasses.fields`, so a new field is
reset with the others by construction (the model is gymnax's ``EnvState``). The simulator's
own state (drum, robot, noise) lives in :class:`leakgym.simulator.BatchSimulator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numba
import numpy as np


@numba.njit(cache=True)
def _shift_rows(buffer, new, rows):
    """``buffer[i] = concat(buffer[i, m:], new[i])`` for each ``i`` of ``rows``, in place
    (``m = new.shape[1]``): one forward copy per row, with no temporary (the overlapping
    NumPy assignment copies the window twice)."""
    length, m = buffer.shape[1], new.shape[1]
    for i in rows:
        for t in range(length - m):
            buffer[i, t] = buffer[i, t + m]
        for t in range(max(m - length, 0), m):  # a window shorter than the step keeps its end
            buffer[i, length - m + t] = new[i, t]


@numba.njit(cache=True)
def _push_decision(
    forces, positions, speeds, new_forces, kinematics, active, samples, det_forces, det_speeds, step_positions
):
    """:meth:`InspectionState.push_decision` (see there), row by row.

    Each active row's windows are read from its stream: the buffer, then the new samples
    (index ``t`` of the stream is ``buffer[t]`` below the buffer length ``L``, new sample
    ``t - L`` from there); after step ``k`` the buffer is the stream's ``[(k+1) S, (k+1) S + L)``."""
    n, length = positions.shape
    k_steps, w = det_speeds.shape[0], det_speeds.shape[2]
    for i in range(n):
        for k in range(k_steps):
            shift = (k + 1) * samples if active[i] else 0
            for j in range(length):
                t = shift + j
                step_positions[k, i, j] = positions[i, t] if t < length else kinematics[i, t - length, 0]
            for j in range(w):
                t = shift + length - w + j
                if t < length:
                    det_forces[k, i, j, 0] = forces[i, t, 0]
                    det_forces[k, i, j, 1] = forces[i, t, 1]
                    det_speeds[k, i, j] = speeds[i, t]
                else:
                    det_forces[k, i, j, 0] = new_forces[i, t - length, 0]
                    det_forces[k, i, j, 1] = new_forces[i, t - length, 1]
                    det_speeds[k, i, j] = kinematics[i, t - length, 1]
        if active[i]:
            total = k_steps * samples
            for j in range(length):  # forward: each read is at or after its write
                t = total + j
                if t < length:
                    forces[i, j, 0] = forces[i, t, 0]
                    forces[i, j, 1] = forces[i, t, 1]
                    positions[i, j] = positions[i, t]
                    speeds[i, j] = speeds[i, t]
                else:
                    forces[i, j, 0] = new_forces[i, t - length, 0]
                    forces[i, j, 1] = new_forces[i, t - length, 1]
                    positions[i, j] = kinematics[i, t - length, 0]
                    speeds[i, j] = kinematics[i, t - length, 1]


def _array(*shape: str | int, fill=0.0, dtype=np.float64):
    """A state field: an ``(N, *shape)`` array of ``dtype`` that holds ``fill`` when fresh.

    ``shape`` entries are ints or the size names of :meth:`InspectionState.fresh`."""
    return field(metadata={"shape": shape, "fill": fill, "dtype": dtype})


@dataclass(eq=False)
class InspectionState:
    """Per-robot episode state of :class:`~leakgym.envs.core.InspectionCore`.

    Every field is an array whose first axis is the robot; the others are named in its
    metadata: ``buffer`` (samples kept for the observation and the detector), ``leaks``
    (most leaks a scenario can hold), ``joints`` and ``bins`` (position bins of the score
    and pass grids).
    """

    # Per position bin: strongest response located there, and entries into it.
    score_grid: np.ndarray = _array("bins")
    pass_grid: np.ndarray = _array("bins", fill=0, dtype=np.int64)
    current_bin: np.ndarray = _array(fill=0, dtype=np.int64)
    # Rolling windows of the newest sensor samples.
    forces: np.ndarray = _array("buffer", 2)  # sensor readings, N
    positions: np.ndarray = _array("buffer")  # m
    speeds: np.ndarray = _array("buffer")  # m/s
    last_command: np.ndarray = _array()
    # The detector's newest output.
    score: np.ndarray = _array()
    phi_hat: np.ndarray = _array()
    # Alarm state machine: armed since ``armed_time``, tracking the peak.
    armed: np.ndarray = _array(fill=False, dtype=bool)
    armed_time: np.ndarray = _array()
    peak_score: np.ndarray = _array()
    peak_phi: np.ndarray = _array()
    peak_size: np.ndarray = _array()
    peak_position: np.ndarray = _array()
    # Strongest recent response, above threshold or not (for re-checks).
    recent_peak_score: np.ndarray = _array()
    recent_peak_position: np.ndarray = _array()
    recent_peak_time: np.ndarray = _array(fill=-math.inf)
    # The scenario's leaks (NaN position past ``leak_count``) and what was found of them.
    leak_position: np.ndarray = _array("leaks", fill=math.nan)
    leak_phi: np.ndarray = _array("leaks")
    leak_found: np.ndarray = _array("leaks", fill=False, dtype=bool)
    leak_phi_error: np.ndarray = _array("leaks", fill=math.nan)
    leak_count: np.ndarray = _array(fill=0, dtype=np.int64)
    miss_charged: np.ndarray = _array("leaks", fill=False, dtype=bool)
    joints: np.ndarray = _array("joints", fill=math.nan)
    # Episode counters.
    alarm_count: np.ndarray = _array(fill=0, dtype=np.int64)
    false_alarms: np.ndarray = _array(fill=0, dtype=np.int64)
    rechecks: np.ndarray = _array(fill=0, dtype=np.int64)
    reversals: np.ndarray = _array(fill=0, dtype=np.int64)
    episode_return: np.ndarray = _array()
    started: np.ndarray = _array(fill=False, dtype=bool)

    @classmethod
    def fresh(cls, n: int, *, buffer: int, leaks: int, joints: int, bins: int) -> "InspectionState":
        """A state of ``n`` robots with every field at its fresh value."""
        sizes = dict(buffer=buffer, leaks=leaks, joints=joints, bins=bins)
        arrays = {}
        for f in fields(cls):
            shape = (n, *(sizes[d] if isinstance(d, str) else d for d in f.metadata["shape"]))
            arrays[f.name] = np.full(shape, f.metadata["fill"], dtype=f.metadata["dtype"])
        return cls(**arrays)

    @property
    def n(self) -> int:
        return int(self.started.shape[0])

    def clear_rows(self, rows) -> None:
        """Put every field of ``rows`` back to its fresh value, in place."""
        rows = np.asarray(rows, dtype=np.int64)
        for f in fields(self):
            getattr(self, f.name)[rows] = f.metadata["fill"]

    def push_samples(self, rows: np.ndarray, forces: np.ndarray, positions: np.ndarray, speeds: np.ndarray) -> None:
        """Shift the rolling windows of ``rows`` by the new samples, in place: ``forces``
        (N, S, 2), ``positions`` and ``speeds`` (N, S), of which only ``rows`` are read."""
        for buffer, new in ((self.forces, forces), (self.positions, positions), (self.speeds, speeds)):
            s = new.shape[1]
            if buffer.flags.c_contiguous:  # rows of (time, channel) flattened: views, no copies
                n = buffer.shape[0]
                _shift_rows(buffer.reshape(n, -1), np.ascontiguousarray(new).reshape(n, -1), rows)
            else:
                buffer[rows, :-s] = buffer[rows, s:]
                buffer[rows, -s:] = new[rows]

    def push_decision(
        self,
        active: np.ndarray,
        forces: np.ndarray,
        kinematics: np.ndarray,
        samples: int,
        det_forces: np.ndarray,
        det_speeds: np.ndarray,
        step_positions: np.ndarray,
    ) -> None:
        """Shift the rolling windows of the ``active`` rows by a decision's ``K`` control steps
        of ``samples`` samples each (``forces`` and ``kinematics`` (N, K * samples, 2), as
        ``K`` calls of :meth:`push_samples` would), and write what each step's windows were:
        the last ``W`` forces and speeds after step ``k`` into ``det_forces[k]`` (K, N, W, 2)
        and ``det_speeds[k]`` (K, N, W), the position windows into ``step_positions[k]``
        (K, N, buffer). Rows not active keep their windows, and each step gets them."""
        _push_decision(
            self.forces,
            self.positions,
            self.speeds,
            forces,
            kinematics,
            active,
            samples,
            det_forces,
            det_speeds,
            step_positions,
        )

    def __setattr__(self, name: str, value) -> None:
        object.__setattr__(self, name, value)
        object.__setattr__(self, "_record", None)  # a field replaced: the record is built again

    def arrays(self) -> EpisodeArrays:
        """The fields as an :class:`EpisodeArrays` record (the same arrays, not copies), the
        form the compiled episode logic (``episode.py``) takes them in. Built once, and again
        after a field is replaced."""
        record = self.__dict__.get("_record")
        if record is None:
            record = EpisodeArrays(*(getattr(self, name) for name in EpisodeArrays._fields))
            object.__setattr__(self, "_record", record)
        return record

    def copy(self) -> "InspectionState":
        """An independent copy (every array copied)."""
        return type(self)(**{f.name: getattr(self, f.name).copy() for f in fields(self)})


# The state's arrays as a record that compiled code takes (numba types a NamedTuple), one
# field per field of InspectionState, in its order.
EpisodeArrays = NamedTuple("EpisodeArrays", [(f.name, np.ndarray) for f in fields(InspectionState)])
EpisodeArrays.__doc__ = (
    """:class:`InspectionState`'s arrays by name, for compiled code (:meth:`InspectionState.arrays`)."""
)
