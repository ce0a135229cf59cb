"""The batched inspection task: N robots, their detectors, alarms, rewards and observations.

This is the one implementation of the pipe-inspection environments' episode logic. The single
Gymnasium env (N = 1), the native vector env and the stable-baselines3 adapter are thin
shells over :class:`InspectionCore`; none of them re-implements any of it.

Alarm logic (detector-agnostic)
-------------------------------
Every control step the detector scores the newest window. A score at or above the
detector's threshold arms the robot's alarm and tracks the peak (score, phi, size,
position). When the score falls below the threshold again, or after
``episode.alarm_hold_max_s``, the peak is raised as one alarm. An alarm within
``episode.match_tolerance`` of a leak not yet found finds it (nearest first); one near an
already-found leak is a re-check (neither rewarded nor penalised); any other alarm is a
false alarm.

Decisions
---------
``step`` holds the action for ``config.decision_steps`` control steps
(``episode.decision_period_s``; one in v0). Every control step runs the simulator, the
detector and the alarm logic; rewards and counters accumulate over the repeat, and a robot
whose episode ends mid-repeat stops there.

With batch-invariant scoring (``episode.batch_invariant`` and a detector built for it) and
at most :data:`DECISION_BATCH_MAX_ROBOTS` robots, a decision takes one kernel call for all
its control steps (the kernel's bits do not depend on how the samples are split into
calls) and one detector call for all their windows (the detector never feeds back into the
physics); one compiled call then runs the episode logic of each step in turn on its rows
of the scores, pausing only to match alarms. Every window gets the bits it has alone, so
the episodes are bit for bit those of one call of each per control step; at small N a
call's fixed cost is most of the step's. A decision in which an episode ends (that robot
stops there) is replayed step by step.

The per-row arithmetic of a control step and of the observation runs compiled, in
:mod:`.episode`; this class keeps the order of the calls and the rare alarm matching. It
calls those functions through :class:`.fixed_call.FixedCall` (numba types a record of arrays
in Python at every call, which costs more than a small batch's work): every array it passes
is its own or is made float64 (int64 for lags), C-contiguous and of a fixed shape first, and
the records of long-lived arrays are the anchor of those calls.
"""

from __future__ import annotations

import dataclasses
import math
import operator

import numba
import numpy as np

from ..angles import angle_error
from ..detectors.protocol import check_detector
from ..physics import contact
from ..physics.kernel_columns import R_POSITION, R_SPEED
from ..simulator import BatchSimulator
from . import episode
from .config import InspectionConfig
from .fixed_call import FixedCall
from .layout import (
    PASSES_SCALE,
    SCORE_HISTORY_MAX,
    feature_names,
    observation_bounds,
    observation_size,
)
from .state import InspectionState

REWARD_TERMS = ("reward_time", "reward_found", "reward_false_alarm", "reward_missed")
_INFO_LAYOUT = episode.info_layout()
# Info keys that exist only for robots that raised an alarm this step (NaN elsewhere).
ALARM_KEYS = ("alarm_position", "alarm_phi", "alarm_size", "alarm_phi_error")
_ALARM_KEY_SET = frozenset(ALARM_KEYS)


def _row_picker(keys_kept):
    """The keys of ``keys_kept`` in the info dict's order, and an ``itemgetter`` of their values
    from a robot's float, int and bool info rows concatenated (as lists) in that order."""
    offsets = (0, len(episode.FLOAT_INFO), len(episode.FLOAT_INFO) + len(episode.INT_INFO))
    kept = [(key, offsets[b] + r) for key, b, r in _INFO_LAYOUT if key in keys_kept]
    return tuple(key for key, _ in kept), operator.itemgetter(*(i for _, i in kept))


_ALL_KEYS, _PICK_ALL = _row_picker(frozenset(episode.INFO_ORDER))
_QUIET_KEYS, _PICK_QUIET = _row_picker(frozenset(episode.INFO_ORDER) - _ALARM_KEY_SET)
_ALARM_FLAG = len(episode.FLOAT_INFO) + len(episode.INT_INFO) + episode.B_ALARM
_SIX_BAR = 6.0e5
# Up to this many robots a batch-invariant detector scores a decision's windows in one call;
# past it a call's fixed cost is small beside its rows, and the per-step calls copy nothing.
DECISION_BATCH_MAX_ROBOTS = 64


@numba.njit(cache=True)
def _clipped_commands(actions, out):
    """``np.minimum(np.maximum(actions, -1), 1)`` into ``out`` (the same values for finite
    input); returns whether every action is finite (``out`` is then complete)."""
    for i in range(actions.size):
        x = actions[i]
        if not np.isfinite(x):
            return False
        x = -1.0 if x < -1.0 else x
        out[i] = 1.0 if x > 1.0 else x
    return True


class InspectionCore:
    """Episode state and logic of N inspection robots, advanced together.

    Parameters
    ----------
    n : int
        Number of robots.
    config : InspectionConfig
    detector : LeakDetector
        Any object meeting :class:`leakgym.detectors.LeakDetector`, scoring (N, W, 2) batches.

    Attributes
    ----------
    state : InspectionState
        The episode state, one row per robot; each of its fields is also an attribute of
        the core (``core.leak_found`` is ``core.state.leak_found``). ``sim`` holds the
        simulator's own state.
    """

    def __init__(self, n: int, config: InspectionConfig, detector) -> None:
        check_detector(detector)
        self.n = n
        self.config = config
        self.detector = detector
        sim_params = config.simulator
        self.sim = BatchSimulator(sim_params, n)
        self.dt = config.timing.control_period_s
        self.obs_window = config.observation.window_samples
        self.det_window = int(detector.window_samples)
        self.buffer_len = max(self.obs_window, self.det_window)
        self.max_leaks = max(config.scenario.leak_count_range[1], 1)
        self.max_joints = max(config.scenario.max_joints, 1)
        self.observation_size = observation_size(config)
        self.decision_steps = config.decision_steps
        self.feature_names = feature_names(config)
        obs_cfg = config.observation
        self.history_bins = obs_cfg.history_bins
        self.track_grid = obs_cfg.history_bins > 0 or obs_cfg.pass_features
        self.bin_m = obs_cfg.history_bin_m
        self.n_bins = math.ceil(config.scenario.section_length / self.bin_m) + 1 if self.track_grid else 1
        self.state = InspectionState.fresh(
            n, buffer=self.buffer_len, leaks=self.max_leaks, joints=self.max_joints, bins=self.n_bins
        )
        # Scratch of one control step: which rows raise an alarm, and what their alarms earn.
        self._alarm_outcome = episode.AlarmOutcome(
            raise_alarm=np.zeros(n, dtype=bool),
            found_reward=np.zeros(n),
            false_reward=np.zeros(n),
            matched=np.zeros(n, dtype=bool),
            phi_error=np.full(n, np.nan),
        )
        rew, ep = config.reward, config.episode
        self._detection_params = episode.DetectionParams(
            lag_offset=self.buffer_len - self.det_window,
            det_window=self.det_window,
            threshold=math.nan,  # read from the detector at each step (it may calibrate lazily)
            memory_s=config.observation.recent_peak_memory_s,
            hold_s=ep.alarm_hold_max_s,
            keep_idle_score=ep.batch_invariant,
            track_grid=self.track_grid,
            position_col=R_POSITION,
            bin_m=self.bin_m,
            score_max=SCORE_HISTORY_MAX,
        )
        self._reward_params = episode.RewardParams(
            position_col=R_POSITION,
            speed_col=R_SPEED,
            end_time=ep.max_time_s - 1e-9,
            time_reward=-rew.time_cost_per_s * self.dt,
            timed_misses=rew.miss_timing != "episode_end",
            missed_penalty=rew.missed_penalty,
            reach_tolerance=ep.match_tolerance,
            reach_margin=rew.miss_margin_m,
        )
        self._end_time = self._reward_params.end_time
        self._observe_params: episode.ObserveParams | None = None  # built by the first observe()
        # The compiled episode logic, called with fixed argument types (see the module notes).
        self._detection_step = FixedCall(episode.detection_step)
        self._reward_step = FixedCall(episode.reward_step)
        self._decision_ends = FixedCall(episode.decision_ends)
        self._decision_logic = FixedCall(episode.decision_logic)
        self._observe_rows = FixedCall(episode.observe_rows)
        self._state_record: object = None
        self._sim_record: episode.SimArrays | None = None
        self._anchor: object = None
        self.batched_decisions = (
            self.decision_steps > 1
            and n <= DECISION_BATCH_MAX_ROBOTS
            and ep.batch_invariant
            and getattr(detector, "batch_invariant", False) is True
        )
        if self.batched_decisions:  # a decision's simulator run and detector windows
            k, w, samples = self.decision_steps, self.det_window, self.sim.samples_per_step
            self._decision_forces = np.empty((k, n, w, 2))
            self._decision_speeds = np.empty((k, n, w))
            self._decision_pressure = np.empty(k * n)
            # The detector's view of them: the K steps' windows as one batch (and the pressures by step).
            self._decision_batch = (
                self._decision_forces.reshape(k * n, w, 2),
                self._decision_speeds.reshape(k * n, w),
                self._decision_pressure.reshape(k, n),
            )
            run = (n, k * samples, 2)
            self._decision_buffers = (
                episode.DecisionSteps(
                    previous_speed=np.empty((k, n)),
                    robot_state=np.empty((k, *self.sim.robot_state.shape)),
                    time=np.empty((k, n)),
                    positions=np.empty((k, n, self.buffer_len)),
                ),
                np.zeros(run),
                np.zeros(run),
                np.zeros(run),
            )
            self._run_params = episode.DecisionParams(
                samples=samples,
                time_step=samples * sim_params.timing.sample_period_s,
                end_time=self._end_time,
                position_col=R_POSITION,
                speed_col=R_SPEED,
            )

    # -- episodes ---------------------------------------------------------------------
    def reset_rows(self, rows, rngs) -> None:
        """Start new episodes in ``rows``, drawing each scenario from the matching Generator."""
        st = self.state
        rows = np.asarray(list(rows), dtype=np.int64)
        st.clear_rows(rows)
        for row, rng in zip(rows, rngs):
            scenario = self.config.simulator.sample_scenario(rng)
            self.sim.load(int(row), scenario)
            leaks = scenario.leaks
            k = leaks.shape[0]
            st.leak_position[row, :k] = leaks[:, contact.COL_POSITION]
            st.leak_phi[row, :k] = leaks[:, contact.COL_PHI]
            st.leak_count[row] = k
            st.joints[row, : scenario.joint_positions.size] = scenario.joint_positions
        st.pass_grid[rows, 0] = 1  # the robot starts in the first bin
        st.started[rows] = True

    def check_action(self, actions) -> np.ndarray:
        """Validate a batch of normalised speed commands: shape (N,) or (N, 1), finite; values
        outside [-1, 1] are clipped (documented), NaN or inf is refused."""
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape not in ((self.n,), (self.n, 1)):
            raise ValueError(f"action must have shape ({self.n}, 1) or ({self.n},), got {actions.shape}")
        actions = actions.reshape(self.n)
        # One compiled pass: np.clip's values for finite input, without NumPy's per-call costs.
        commands = np.empty(self.n)
        if _clipped_commands(actions, commands):
            return commands
        finite = np.isfinite(actions)  # name the first few, not every action of a large batch
        bad = np.flatnonzero(~finite)
        shown = ", ".join(f"[{i}]={float(actions[i])}" for i in bad[:5]) + (", ..." if bad.size > 5 else "")
        raise ValueError(f"action must be finite: {bad.size} of {actions.size} entries are not ({shown})")

    def step(self, actions, active=None):
        """Advance the active robots one decision: ``decision_steps`` control steps.

        Returns
        -------
        reward : (N,) float64
            Summed over the decision's control steps.
        terminated, truncated : (N,) bool
        info : dict of (N,) arrays, including each reward term (summed). ``alarm`` says
            whether any alarm was raised during the decision; the ``alarm_*`` keys describe
            the last one; the other keys are those of each robot's last control step.
        """
        return self.step_checked(self.check_action(actions), active)

    def step_checked(self, commands: np.ndarray, active=None):
        """:meth:`step` with ``commands`` already validated by :meth:`check_action`."""
        out = self.decide(commands, active)
        blocks = (out.finfo, out.iinfo, out.binfo)
        return out.reward, out.terminated, out.truncated, {key: blocks[b][row] for key, b, row in _INFO_LAYOUT}

    def decide(self, commands: np.ndarray, active=None, out: episode.StepOutput | None = None) -> episode.StepOutput:
        """:meth:`step_checked`'s decision, returned as the fresh blocks of
        :class:`.episode.StepOutput` (reward, flags, info rows; :meth:`row_info` reads a robot's).

        ``commands`` come from :meth:`check_action` ((N,) float64, C-contiguous). ``out``:
        blocks of :func:`.episode.blank_output` of N robots to write instead (every entry is
        written), for a caller that copies what it keeps before the next decision."""
        started = self.state.started
        if active is None:
            active = np.ones(self.n, dtype=bool)
            if not started.all():
                raise RuntimeError("step() called before reset(): call reset() to start an episode")
        else:
            active = np.array(active, dtype=bool).reshape(self.n)  # a copy: the live mask below shrinks in place
            if not started.all() and not np.all(started[active]):
                raise RuntimeError("step() called before reset(): call reset() to start an episode")
        # One fresh block per dtype holds the decision's info; the dict's arrays are its rows.
        if out is None:
            out = episode.blank_output(self.n)
        if self.batched_decisions:
            self._batched_decision(commands, active, out)
        else:
            self._stepwise_decision(commands, active, out)
        return out

    @staticmethod
    def row_info(out: episode.StepOutput, row: int) -> dict:
        """One robot's info of a decision as Python scalars, in the info dict's key order;
        the ``alarm_*`` keys only if it raised an alarm (the single env's info)."""
        values = out.finfo[:, row].tolist() + out.iinfo[:, row].tolist() + out.binfo[:, row].tolist()
        if values[_ALARM_FLAG]:
            return dict(zip(_ALL_KEYS, _PICK_ALL(values)))
        return dict(zip(_QUIET_KEYS, _PICK_QUIET(values)))

    def _control_step(self, commands, active, first, out: episode.StepOutput) -> None:
        """Advance the active robots one control step, writing (``first``) or merging its
        reward, flags and info into the decision's (see :func:`.episode.reward_step`)."""
        st, sim = self.state, self.sim
        previous_speed = sim.robot_state[:, R_SPEED].copy()
        samples = sim.step(commands, active)
        rows = np.flatnonzero(active)
        # Shift the rolling windows of the active rows by one control step.
        st.push_samples(rows, samples.forces, samples.kinematics[..., 0], samples.kinematics[..., 1])
        detection = self.detector.score_windows(
            st.forces[:, -self.det_window :], st.speeds[:, -self.det_window :], sim.pressure
        )
        self._episode_step(first, commands, active, detection, previous_speed, out)

    def _batched_decision(self, commands, active, out: episode.StepOutput) -> None:
        """:meth:`step_checked`'s control steps with one simulator run and one detector call.

        The kernel runs the decision's samples in one call (its bits do not depend on the
        split); :func:`.episode.decision_ends` recovers each step's state from the run, and
        :meth:`.InspectionState.push_decision` each step's windows. If an active robot's
        episode ends before the last step (it would stop there), the run is undone and the
        decision replayed step by step. Otherwise the detector scores every step's windows
        at once and :func:`.episode.decision_logic` runs the steps' episode logic, pausing
        for alarm matching."""
        st, sim, n = self.state, self.sim, self.n
        k_steps = self.decision_steps
        steps, new_forces, new_kinematics, new_truth = self._decision_buffers
        saved = (sim.drum_state.copy(), sim.robot_state.copy(), sim.counters.copy())
        speed_before = saved[1][:, R_SPEED]
        sim.advance(commands, active, new_forces, new_kinematics, new_truth)
        arrays, sim_arrays, anchor = self._records()
        if self._decision_ends(
            anchor,
            active,
            speed_before,
            sim.robot_state,
            new_kinematics,
            sim.time,
            sim.section_length,
            self._run_params,
            steps,
        ):
            sim.drum_state[:], sim.robot_state[:], sim.counters[:] = saved
            self._stepwise_decision(commands, active, out)
            return
        sim.time[:] = steps.time[-1]
        forces, speeds = self._decision_forces, self._decision_speeds
        st.push_decision(active, new_forces, new_kinematics, sim.samples_per_step, forces, speeds, steps.positions)
        batch_forces, batch_speeds, step_pressure = self._decision_batch
        step_pressure[:] = sim.pressure  # each step's windows in turn, as np.tile
        detection = self.detector.score_windows(batch_forces, batch_speeds, self._decision_pressure)
        shape = (k_steps, n)
        score = _float64(detection.score).reshape(shape)
        selection = getattr(detection, "selection", None)
        scored = episode.DecisionDetection(
            score=score,
            selection=score if selection is None else _float64(selection).reshape(shape),
            lag=np.ascontiguousarray(detection.lag, dtype=np.int64).reshape(shape),
            size=_float64(detection.size).reshape(shape),
            phi=np.remainder(np.asarray(detection.phi, dtype=np.float64), 2.0 * np.pi).reshape(shape),
        )
        params = self._current_detection_params()
        outcome = self._alarm_outcome
        k, resume = 0, False
        while True:
            k = self._decision_logic(
                anchor,
                k,
                resume,
                active,
                commands,
                steps,
                scored,
                arrays,
                sim_arrays,
                params,
                self._reward_params,
                outcome,
                out,
            )
            if k == k_steps:
                return
            self._alarms(np.flatnonzero(outcome.raise_alarm))
            resume = True

    def _stepwise_decision(self, commands, active, out: episode.StepOutput) -> None:
        """:meth:`step_checked`'s control steps one by one, each with its own detector call."""
        self._control_step(commands, active, True, out)
        for _ in range(self.decision_steps - 1):
            active &= ~(out.terminated | out.truncated)
            if not active.any():
                break
            self._control_step(commands, active, False, out)

    def _current_detection_params(self) -> episode.DetectionParams:
        """The detection parameters with the detector's threshold now (it may calibrate lazily)."""
        params = self._detection_params
        threshold = float(self.detector.threshold)
        if params.threshold != threshold:  # the first step, or the detector's threshold changed
            params = self._detection_params = params._replace(threshold=threshold)
        return params

    def _episode_step(self, first, commands, active, detection, previous_speed, out) -> None:
        """One control step's episode logic on the detector's output ``detection`` of it:
        the angle estimates, the alarm state machine and matching, rewards and info."""
        st, n = self.state, self.n
        np.remainder(np.asarray(detection.phi, dtype=np.float64), 2.0 * np.pi, out=st.phi_hat)
        score = _float64(detection.score).reshape(n)
        selection = getattr(detection, "selection", None)
        scored = episode.Detection(
            score=score,
            selection=score if selection is None else _float64(selection).reshape(n),
            lag=np.ascontiguousarray(detection.lag, dtype=np.int64).reshape(n),
            size=_float64(detection.size).reshape(n),
        )
        outcome = self._alarm_outcome
        params = self._current_detection_params()
        arrays, sim_arrays, anchor = self._records()
        if self._detection_step(anchor, active, scored, arrays, arrays.positions, sim_arrays, params, outcome):
            self._alarms(np.flatnonzero(outcome.raise_alarm))
        self._reward_step(
            anchor,
            first,
            active,
            commands,
            outcome,
            previous_speed,
            arrays,
            sim_arrays,
            self._reward_params,
            out,
        )

    def _records(self) -> tuple:
        """The state's and the simulator's array records, and the anchor of the compiled calls
        (:class:`.fixed_call.FixedCall`): a new one whenever a record is built again, after an
        array of the state or the simulator was replaced."""
        arrays, sim, held = self.state.arrays(), self.sim, self._sim_record
        if (
            arrays is not self._state_record
            or held is None
            or held.robot_state is not sim.robot_state
            or held.time is not sim.time
            or held.section_length is not sim.section_length
            or held.pressure is not sim.pressure
        ):
            self._sim_record = episode.SimArrays(
                robot_state=sim.robot_state, time=sim.time, section_length=sim.section_length, pressure=sim.pressure
            )
            self._state_record = arrays
            self._anchor = object()
        return arrays, self._sim_record, self._anchor

    def _alarms(self, rows: np.ndarray) -> None:
        """Match the alarms raised in ``rows`` to leaks (see the module notes), into the
        counters and ``self._alarm_outcome`` (reward found, false-alarm reward, matched,
        angle error). A Python loop: alarms are rare, and these bits stay NumPy's and libm's."""
        rew, tol, st = self.config.reward, self.config.episode.match_tolerance, self.state
        outcome = self._alarm_outcome
        found_reward, false_reward, matched, phi_error = (
            outcome.found_reward,
            outcome.false_reward,
            outcome.matched,
            outcome.phi_error,
        )
        for row in rows:
            st.alarm_count[row] += 1
            distance = np.abs(st.leak_position[row] - st.peak_position[row])
            candidates = np.where(~st.leak_found[row] & (distance <= tol), distance, np.inf)
            k = int(np.argmin(candidates))
            if np.isfinite(candidates[k]):
                error = float(angle_error(st.peak_phi[row], st.leak_phi[row, k]))
                st.leak_found[row, k] = True
                st.leak_phi_error[row, k] = error
                scale = math.radians(rew.phi_accuracy_scale_deg)
                found_reward[row] = rew.found_reward + rew.phi_accuracy_reward * math.exp(-((error / scale) ** 2))
                matched[row] = True
                phi_error[row] = error
            elif np.any(distance <= tol):
                st.rechecks[row] += 1
            else:
                st.false_alarms[row] += 1
                false_reward[row] = -rew.false_alarm_penalty

    # -- observations -----------------------------------------------------------------
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return observation_bounds(self.config)

    def observe(self) -> np.ndarray:
        """Fresh (N, observation_size) float32 observations of every robot."""
        cfg, st = self.config, self.state
        obs_cfg = cfg.observation
        obs = np.empty((self.n, self.observation_size), dtype=np.float32)
        features = obs_cfg.mode != "traces"
        # cos and sin stay NumPy's (the compiled libm ones may round differently).
        cos_phi, sin_phi = (np.cos(st.phi_hat), np.sin(st.phi_hat)) if features else (st.phi_hat, st.phi_hat)
        threshold = float(self.detector.threshold)
        params = self._observe_params
        if params is None or params.threshold != threshold:  # built once, again if the threshold moves
            params = self._observe_params = episode.ObserveParams(
                window=0 if obs_cfg.mode == "features" else self.obs_window,
                force_scale=obs_cfg.force_scale,
                force_clip=obs_cfg.force_clip,
                features=features,
                position_col=R_POSITION,
                speed_col=R_SPEED,
                max_speed=cfg.robot.max_speed,
                threshold=threshold,
                spacing=cfg.scenario.joint_spacing,
                max_time=cfg.episode.max_time_s,
                pressure_scale=_SIX_BAR,
                history_bins=self.history_bins,
                pass_features=obs_cfg.pass_features,
                pass_lookahead=obs_cfg.pass_lookahead_m,
                bin_m=self.bin_m,
                passes_scale=PASSES_SCALE,
            )
        arrays, sim_arrays, anchor = self._records()
        self._observe_rows(anchor, obs, arrays, sim_arrays, cos_phi, sin_phi, params)
        return obs


def _float64(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def _state_field(name: str) -> property:
    def get(self):
        return getattr(self.state, name)

    def set(self, value):
        setattr(self.state, name, value)

    return property(get, set, doc=f"``self.state.{name}``")


# Each state field stays readable as an attribute of the core (``core.leak_found``...).
for _field in dataclasses.fields(InspectionState):
    setattr(InspectionCore, _field.name, _state_field(_field.name))
del _field
