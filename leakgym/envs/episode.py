"""Compiled per-control-step episode logic of :class:`~leakgym.envs.core.InspectionCore`.

As NumPy calls on (N,) arrays a step of this logic is some hundred calls, whose overhead
outweighs the arithmetic at small N. It is therefore written here once, row by row, in
compiled functions that update the state in place:

* :func:`detection_step`: the detector's newest output into the score and pass grids, the
  recent-peak memory and the alarm state machine; it marks the rows that raise an alarm;
* :func:`reward_step`: the alarm reset, episode end, rewards, counters and the step's info,
  accumulated over a decision's control steps;
* :func:`observe_rows`: the observation vector;
* :func:`decision_ends` and :func:`decision_logic`: a decision's control steps after one
  simulator run and one detector call for all of them (``InspectionCore._batched_decision``):
  each step's state from the run, and the two functions above, step by step, in one call.

They take records of arrays (:class:`SimArrays`, :class:`Detection`, :class:`AlarmOutcome`,
:class:`StepOutput`, the state's ``EpisodeArrays``) and of scalars (:class:`DetectionParams`,
:class:`RewardParams`, :class:`ObserveParams`): NamedTuples, which numba compiles to plain
fields, so every array is named where it is passed and read.

Matching a raised alarm to a leak stays in Python (``InspectionCore._alarms``): alarms are
rare, and its ``math.exp`` and NumPy angle arithmetic then keep their exact bits.

Every expression keeps the operation order of the NumPy code it replaces, no function
uses fast-math, and division by zero gives inf or NaN as in NumPy (``error_model``), so
results are bit-identical (``benchmarks/trajectory_hash.py``). The scalar functions mirror
NumPy's clip, minimum and maximum down to NaN and signed zeros. Transcendental functions
(``cos``, ``sin``) are left to NumPy, whose SIMD versions may round differently from libm.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

# Rows of the info blocks (see :func:`info_layout`), one (K, N) block per dtype.
FLOAT_INFO = (
    "reward_found",
    "reward_false_alarm",
    "alarm_position",
    "alarm_phi",
    "alarm_size",
    "alarm_phi_error",
    "reward_time",
    "reward_missed",
    "position",
    "speed",
    "time",
    "detector_score",
    "detector_phi",
    "episode_return",
)
INT_INFO = ("leaks_found", "leaks_total", "false_alarms", "alarms", "rechecks", "reversals", "missed")
BOOL_INFO = ("alarm", "alarm_matched")
# The info dict's key order (that of the NumPy implementation).
INFO_ORDER = (
    "reward_found",
    "reward_false_alarm",
    "alarm",
    "alarm_position",
    "alarm_phi",
    "alarm_size",
    "alarm_matched",
    "alarm_phi_error",
    "reward_time",
    "reward_missed",
    "position",
    "speed",
    "time",
    "detector_score",
    "detector_phi",
    "leaks_found",
    "leaks_total",
    "false_alarms",
    "alarms",
    "rechecks",
    "reversals",
    "missed",
    "episode_return",
)
(
    F_FOUND,
    F_FALSE,
    F_ALARM_POSITION,
    F_ALARM_PHI,
    F_ALARM_SIZE,
    F_ALARM_PHI_ERROR,
    F_TIME_REWARD,
    F_MISSED_REWARD,
    F_POSITION,
    F_SPEED,
    F_TIME,
    F_SCORE,
    F_PHI,
    F_RETURN,
) = range(len(FLOAT_INFO))
I_FOUND, I_TOTAL, I_FALSE, I_ALARMS, I_RECHECKS, I_REVERSALS, I_MISSED = range(len(INT_INFO))
B_ALARM, B_MATCHED = range(len(BOOL_INFO))


class SimArrays(NamedTuple):
    """The simulator's arrays the episode logic reads (:class:`leakgym.simulator.BatchSimulator`)."""

    robot_state: np.ndarray  # (N, ROBOT_STATE_SIZE) float64, columns ``kernel_columns.R_*``
    time: np.ndarray  # (N,) float64, s
    section_length: np.ndarray  # (N,) float64, m
    pressure: np.ndarray  # (N,) float64, Pa


class Detection(NamedTuple):
    """The detector's output of one control step, (N,) each (``LeakDetector.score_windows``)."""

    score: np.ndarray  # float64
    selection: np.ndarray  # float64: what an armed alarm maximises (the score itself by default)
    lag: np.ndarray  # int64: samples from the window's end to the event
    size: np.ndarray  # float64


class AlarmOutcome(NamedTuple):
    """Scratch of one control step: the rows that raise an alarm and what their alarms earn."""

    raise_alarm: np.ndarray  # (N,) bool
    found_reward: np.ndarray  # (N,) float64
    false_reward: np.ndarray  # (N,) float64
    matched: np.ndarray  # (N,) bool
    phi_error: np.ndarray  # (N,) float64, rad; NaN without a matched alarm


class StepOutput(NamedTuple):
    """A decision's reward, flags and info blocks (rows :data:`FLOAT_INFO`, :data:`INT_INFO`,
    :data:`BOOL_INFO`), written by :func:`reward_step`."""

    reward: np.ndarray  # (N,) float64
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    finfo: np.ndarray  # (len(FLOAT_INFO), N) float64
    iinfo: np.ndarray  # (len(INT_INFO), N) int64
    binfo: np.ndarray  # (len(BOOL_INFO), N) bool


class DetectionParams(NamedTuple):
    """The scalars of :func:`detection_step`."""

    lag_offset: int  # samples of the buffer before the detector's window
    det_window: int  # samples of the detector's window
    threshold: float
    memory_s: float  # how long a recent peak is remembered
    hold_s: float  # longest an armed alarm waits for the score to fall
    keep_idle_score: bool  # idle rows keep their score (``episode.batch_invariant``)
    track_grid: bool  # update the score and pass grids
    position_col: int
    bin_m: float
    score_max: float  # score grid's clip, in thresholds


class RewardParams(NamedTuple):
    """The scalars of :func:`reward_step`."""

    position_col: int
    speed_col: int
    end_time: float  # s: episodes truncate from here on
    time_reward: float  # per control step
    timed_misses: bool  # ``reward.miss_timing = "passed"``
    missed_penalty: float
    reach_tolerance: float  # m
    reach_margin: float  # m


class ObserveParams(NamedTuple):
    """The scalars of :func:`observe_rows`."""

    window: int  # force samples per channel written first (0: none)
    force_scale: float
    force_clip: float
    features: bool  # write the scalar features
    position_col: int
    speed_col: int
    max_speed: float
    threshold: float
    spacing: float  # joint spacing, m
    max_time: float  # s
    pressure_scale: float  # Pa
    history_bins: int
    pass_features: bool
    pass_lookahead: float  # m
    bin_m: float
    passes_scale: float


class DecisionSteps(NamedTuple):
    """A decision's control steps as the simulator ran them, row ``k`` of each the state after
    step ``k`` (:func:`decision_ends`, :func:`decision_logic`)."""

    previous_speed: np.ndarray  # (K, N) float64: speeds before the step
    robot_state: np.ndarray  # (K, N, ROBOT_STATE_SIZE) float64: its position and speed columns after the step
    time: np.ndarray  # (K, N) float64, s
    positions: np.ndarray  # (K, N, buffer) float64: the position windows


class DecisionParams(NamedTuple):
    """The scalars of :func:`decision_ends`."""

    samples: int  # sensor samples per control step
    time_step: float  # s per control step, as ``BatchSimulator.step`` adds it
    end_time: float  # s: episodes truncate from here on (``RewardParams.end_time``)
    position_col: int
    speed_col: int


class DecisionDetection(NamedTuple):
    """The detector's outputs of a decision's windows, row ``k`` those of control step ``k``."""

    score: np.ndarray  # (K, N) float64
    selection: np.ndarray  # (K, N) float64
    lag: np.ndarray  # (K, N) int64
    size: np.ndarray  # (K, N) float64
    phi: np.ndarray  # (K, N) float64, rad, in [0, 2 pi) (``np.remainder`` of the detector's)


def info_layout() -> tuple[tuple[str, int, int], ...]:
    """``(key, block, row)`` of each info key in :data:`INFO_ORDER`; block 0 float, 1 int, 2 bool."""
    where = {}
    for block, names in enumerate((FLOAT_INFO, INT_INFO, BOOL_INFO)):
        for row, name in enumerate(names):
            where[name] = (name, block, row)
    assert set(where) == set(INFO_ORDER)
    return tuple(where[name] for name in INFO_ORDER)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _clip(x, lo, hi):
    """``np.clip`` of one float, as NumPy computes it: NaN and a signed zero at a bound of
    zero pass through (``np.clip(-0.0, 0.0, 1.0)`` is ``-0.0``)."""
    x = lo if x < lo else x
    return hi if x > hi else x


@numba.njit(cache=True, error_model="numpy", inline="always")
def _maximum(a, b):
    """``np.maximum`` of two floats: NaN propagates, and of equal values the second."""
    if a != a:
        return a
    return a if a > b else b


@numba.njit(cache=True, error_model="numpy", inline="always")
def _bin(position, bin_m, n_bins):
    """``InspectionCore._bin`` of one position (positions off the section clip to its ends)."""
    b = np.int64(np.floor(position / bin_m))
    return min(max(b, 0), n_bins - 1)


@numba.njit(cache=True, error_model="numpy")
def detection_step(active, detection, state, positions, sim, p, outcome):
    """The detector's output of one control step into the episode state, in place.

    ``score`` becomes the detector's score on active rows; idle rows keep theirs with
    ``keep_idle_score`` (``episode.batch_invariant``), else get 0. An armed alarm
    keeps the estimates of its window with the highest ``det_selection`` (the score itself
    for detectors without one), and ``peak_score`` holds that selection. ``raise_alarm``
    (out) marks the active rows whose alarm is raised now. Returns their number. The alarms'
    outcome (``found_reward`` ... ``phi_error``, filled in by ``InspectionCore._alarms``)
    is reset to no alarm.

    Parameters
    ----------
    active : (N,) bool
    detection : Detection
    state : EpisodeArrays
        The episode state (``InspectionState.arrays()``), updated; its ``positions`` are not read.
    positions : (N, buffer) float64
        The position window after this control step (``state.positions`` once the step's
        samples are in; a decision's earlier steps pass their own, :func:`decision_logic`).
    sim : SimArrays
    p : DetectionParams
    outcome : AlarmOutcome
        ``raise_alarm`` written; the rest reset.
    """
    det_score, det_selection, det_lag, det_size = detection.score, detection.selection, detection.lag, detection.size
    phi_hat, score = state.phi_hat, state.score
    recent_score, recent_position, recent_time = (
        state.recent_peak_score,
        state.recent_peak_position,
        state.recent_peak_time,
    )
    armed, armed_time, peak_score = state.armed, state.armed_time, state.peak_score
    peak_phi, peak_size, peak_position = state.peak_phi, state.peak_size, state.peak_position
    score_grid, pass_grid, current_bin = state.score_grid, state.pass_grid, state.current_bin
    time, robot_state = sim.time, sim.robot_state
    lag_offset, det_window, threshold, memory_s, hold_s = p.lag_offset, p.det_window, p.threshold, p.memory_s, p.hold_s
    keep_idle_score, track_grid, position_col, bin_m, score_max = (
        p.keep_idle_score,
        p.track_grid,
        p.position_col,
        p.bin_m,
        p.score_max,
    )
    raise_alarm, found_reward, false_reward = outcome.raise_alarm, outcome.found_reward, outcome.false_reward
    matched, phi_error = outcome.matched, outcome.phi_error
    n = active.shape[0]
    n_bins = score_grid.shape[1]
    raised = 0
    for i in range(n):
        on = active[i]
        s = det_score[i] if on else 0.0
        if on or not keep_idle_score:
            score[i] = s
        lag = min(max(det_lag[i], 0), det_window - 1)
        event = positions[i, lag_offset + lag]
        if track_grid and on:
            where = _bin(event, bin_m, n_bins)
            rel = _clip(s / threshold, 0.0, score_max)
            score_grid[i, where] = _maximum(score_grid[i, where], rel)
            now = _bin(robot_state[i, position_col], bin_m, n_bins)
            if now != current_bin[i]:
                pass_grid[i, now] += 1
            current_bin[i] = now
        t = time[i]
        # Remember the strongest recent response, above threshold or not (for re-checks).
        if on and (s > recent_score[i] or t - recent_time[i] > memory_s):
            recent_score[i] = s
            recent_position[i] = event
            recent_time[i] = t
        # Alarm state machine.
        above = on and s >= threshold
        start = above and not armed[i]
        if start:
            armed_time[i] = t
        if (above and det_selection[i] > peak_score[i]) or start:
            peak_score[i] = det_selection[i]
            peak_phi[i] = phi_hat[i]
            peak_size[i] = det_size[i]
            peak_position[i] = event
        if start:
            armed[i] = True
        fire = on and armed[i] and (not above or t - armed_time[i] >= hold_s)
        raise_alarm[i] = fire
        if fire:
            raised += 1
        found_reward[i] = 0.0
        false_reward[i] = 0.0
        matched[i] = False
        phi_error[i] = np.nan
    return raised


@numba.njit(cache=True, error_model="numpy")
def reward_step(first, active, commands, outcome, previous_speed, state, sim, p, out):
    """Alarm reset, episode end, rewards and counters of one control step, in place.

    The step's reward, flags and info go to ``reward``, ``terminated``, ``truncated`` and the
    info blocks (rows :data:`FLOAT_INFO`, :data:`INT_INFO`, :data:`BOOL_INFO`): written on
    the ``first`` control step of a decision, merged into them on the later ones (reward
    terms summed, ``alarm`` or-ed, the ``alarm_*`` keys of the newest alarm, the others of
    the rows still live).

    Parameters
    ----------
    first : bool
    active : (N,) bool
    commands : (N,) float64
    outcome : AlarmOutcome
    previous_speed : (N,) float64
        Speeds before the control step.
    state : EpisodeArrays
        Updated.
    sim : SimArrays
    p : RewardParams
    out : StepOutput
        Written or merged into.
    """
    raise_alarm, found_reward, false_reward = outcome.raise_alarm, outcome.found_reward, outcome.false_reward
    matched, phi_error = outcome.matched, outcome.phi_error
    robot_state, section_length, time = sim.robot_state, sim.section_length, sim.time
    position_col, speed_col, end_time, time_reward = p.position_col, p.speed_col, p.end_time, p.time_reward
    timed_misses, missed_penalty, reach_tolerance, reach_margin = (
        p.timed_misses,
        p.missed_penalty,
        p.reach_tolerance,
        p.reach_margin,
    )
    score, phi_hat, armed, peak_score = state.score, state.phi_hat, state.armed, state.peak_score
    peak_phi, peak_size, peak_position = state.peak_phi, state.peak_size, state.peak_position
    leak_position, leak_found, leak_count = state.leak_position, state.leak_found, state.leak_count
    miss_charged, episode_return, reversals = state.miss_charged, state.episode_return, state.reversals
    last_command, alarm_count, false_alarms, rechecks = (
        state.last_command,
        state.alarm_count,
        state.false_alarms,
        state.rechecks,
    )
    reward, terminated, truncated = out.reward, out.terminated, out.truncated
    finfo, iinfo, binfo = out.finfo, out.iinfo, out.binfo
    n = active.shape[0]
    leaks = leak_found.shape[1]
    for i in range(n):
        on = active[i]
        fire = raise_alarm[i]
        if fire:
            armed[i] = False
            peak_score[i] = 0.0
        position = robot_state[i, position_col]
        speed = robot_state[i, speed_col]
        term = on and position >= section_length[i]
        trunc = on and not term and time[i] >= end_time
        done = term or trunc
        found = 0
        for k in range(leaks):
            if leak_found[i, k]:
                found += 1
        missed = leak_count[i] - found if done else 0
        reward_time = time_reward if on else 0.0
        if timed_misses:
            # reward.miss_timing = "passed" (InspectionCore._timed_misses): charge a leak not
            # found once passed, refund it when found later, charge the rest at the end.
            net = 0
            for k in range(leaks):
                lp = leak_position[i, k]
                present = not np.isnan(lp)
                passed = present and position > lp + reach_tolerance + reach_margin
                charge = on and present and not leak_found[i, k] and not miss_charged[i, k] and (passed or done)
                refund = on and leak_found[i, k] and miss_charged[i, k]
                miss_charged[i, k] = (miss_charged[i, k] or charge) and not refund and not done
                net += (1 if refund else 0) - (1 if charge else 0)
            reward_missed = missed_penalty * np.float64(net)
        else:
            reward_missed = -missed_penalty * np.float64(missed)
        r = reward_time + found_reward[i] + false_reward[i] + reward_missed
        episode_return[i] += r
        if on and ((speed > 0.0 and previous_speed[i] < 0.0) or (speed < 0.0 and previous_speed[i] > 0.0)):
            reversals[i] += 1
        if on:
            last_command[i] = commands[i]
        if first:
            reward[i] = r
            terminated[i] = term
            truncated[i] = trunc
            finfo[F_FOUND, i] = found_reward[i]
            finfo[F_FALSE, i] = false_reward[i]
            finfo[F_TIME_REWARD, i] = reward_time
            finfo[F_MISSED_REWARD, i] = reward_missed
            iinfo[I_MISSED, i] = missed
            binfo[B_ALARM, i] = fire
        else:
            reward[i] += r
            terminated[i] = terminated[i] or term
            truncated[i] = truncated[i] or trunc
            finfo[F_FOUND, i] += found_reward[i]
            finfo[F_FALSE, i] += false_reward[i]
            finfo[F_TIME_REWARD, i] += reward_time
            finfo[F_MISSED_REWARD, i] += reward_missed
            iinfo[I_MISSED, i] += missed
            binfo[B_ALARM, i] = binfo[B_ALARM, i] or fire
        if first or fire:
            finfo[F_ALARM_POSITION, i] = peak_position[i] if fire else np.nan
            finfo[F_ALARM_PHI, i] = peak_phi[i] if fire else np.nan
            finfo[F_ALARM_SIZE, i] = peak_size[i] if fire else np.nan
            finfo[F_ALARM_PHI_ERROR, i] = phi_error[i]
            binfo[B_MATCHED, i] = matched[i]
        if first or on:
            finfo[F_POSITION, i] = position
            finfo[F_SPEED, i] = speed
            finfo[F_TIME, i] = time[i]
            finfo[F_SCORE, i] = score[i]
            finfo[F_PHI, i] = phi_hat[i]
            finfo[F_RETURN, i] = episode_return[i]
            iinfo[I_FOUND, i] = found
            iinfo[I_TOTAL, i] = leak_count[i]
            iinfo[I_FALSE, i] = false_alarms[i]
            iinfo[I_ALARMS, i] = alarm_count[i]
            iinfo[I_RECHECKS, i] = rechecks[i]
            iinfo[I_REVERSALS, i] = reversals[i]


@numba.njit(cache=True, error_model="numpy")
def decision_ends(active, speed_before, final_state, kinematics, time, section_length, p, steps):
    """Fill ``steps`` (:class:`DecisionSteps`, all but ``positions``) from one simulator run
    of a decision's ``K`` control steps; return whether an active robot's episode ends before
    the last of them (the caller then replays the decision step by step).

    Parameters
    ----------
    active : (N,) bool
        The robots the run advanced; the others kept their state.
    speed_before : (N,) float64
        Speeds before the run.
    final_state : (N, ROBOT_STATE_SIZE) float64
        The robot state after the run.
    kinematics : (N, K * samples, 2) float64
        Position and speed per sample; a step's last sample is the kernel's state after it.
    time : (N,) float64
        Times before the run: each step adds ``p.time_step`` to the active rows, as
        ``BatchSimulator.step`` does.
    section_length : (N,) float64
        m.
    p : DecisionParams
    steps : DecisionSteps
        Written (not ``positions``).
    """
    k_steps, n, width = steps.robot_state.shape
    samples, time_step, end_time = p.samples, p.time_step, p.end_time
    position_col, speed_col = p.position_col, p.speed_col
    ends_early = False
    for i in range(n):
        t = time[i]
        for k in range(k_steps):
            for c in range(width):
                steps.robot_state[k, i, c] = final_state[i, c]
            if active[i]:
                last = (k + 1) * samples - 1
                position = kinematics[i, last, 0]
                steps.robot_state[k, i, position_col] = position
                steps.robot_state[k, i, speed_col] = kinematics[i, last, 1]
                t = t + time_step
                # reward_step's episode end (terminated or truncated)
                if k < k_steps - 1 and (position >= section_length[i] or t >= end_time):
                    ends_early = True
            steps.time[k, i] = t
            steps.previous_speed[k, i] = speed_before[i] if k == 0 else steps.robot_state[k - 1, i, speed_col]
    return ends_early


@numba.njit(cache=True, error_model="numpy")
def decision_logic(start, resume, active, commands, steps, detection, state, sim, dp, rp, outcome, out):
    """The episode logic of a decision's control steps from ``start`` on, on the detector's
    outputs of all their windows: per step, :func:`detection_step` then :func:`reward_step`.

    Stops before the reward of a step whose alarms were raised and returns that step, with
    ``outcome.raise_alarm`` marking them: the caller matches them to leaks
    (``InspectionCore._alarms``) and calls again with that ``start`` and ``resume``, which
    goes on from the step's reward. Returns ``K`` when the decision is done.

    Parameters
    ----------
    start : int
    resume : bool
        Step ``start``'s detection already ran (its alarms are matched).
    active : (N,) bool
        The robots of the decision; none of their episodes ends before its last step.
    commands : (N,) float64
    steps : DecisionSteps
    detection : DecisionDetection
    state : EpisodeArrays
        Updated (its ``phi_hat`` becomes each step's angles in turn).
    sim : SimArrays
        Its ``section_length`` and ``pressure`` (the rest comes from ``steps``).
    dp, rp : DetectionParams, RewardParams
    outcome : AlarmOutcome
    out : StepOutput
        Written by the first step, merged into by the others.
    """
    k_steps = steps.time.shape[0]
    phi_hat = state.phi_hat
    for k in range(start, k_steps):
        step_sim = SimArrays(steps.robot_state[k], steps.time[k], sim.section_length, sim.pressure)
        if not (resume and k == start):
            for i in range(phi_hat.shape[0]):
                phi_hat[i] = detection.phi[k, i]
            scored = Detection(detection.score[k], detection.selection[k], detection.lag[k], detection.size[k])
            if detection_step(active, scored, state, steps.positions[k], step_sim, dp, outcome):
                return k
        reward_step(k == 0, active, commands, outcome, steps.previous_speed[k], state, step_sim, rp, out)
    return k_steps


@numba.njit(cache=True, error_model="numpy")
def observe_rows(obs, state, sim, cos_phi, sin_phi, p):
    """Write every robot's observation into ``obs`` (N, size) float32 (see ``layout``).

    ``window`` > 0 writes the force windows first (the last ``window`` samples of
    ``forces``); ``features`` writes the scalar features after them.

    Parameters
    ----------
    obs : (N, size) float32
        Written.
    state : EpisodeArrays
    sim : SimArrays
    cos_phi, sin_phi : (N,) float64
        NumPy's cosine and sine of the angle estimates (``state.phi_hat``).
    p : ObserveParams
    """
    forces, last_command, score = state.forces, state.last_command, state.score
    recent_score, recent_position, joints = state.recent_peak_score, state.recent_peak_position, state.joints
    alarm_count, score_grid, current_bin, pass_grid = (
        state.alarm_count,
        state.score_grid,
        state.current_bin,
        state.pass_grid,
    )
    robot_state, section_length, time, pressure = sim.robot_state, sim.section_length, sim.time, sim.pressure
    window, force_scale, force_clip, features = p.window, p.force_scale, p.force_clip, p.features
    position_col, speed_col, max_speed, threshold = p.position_col, p.speed_col, p.max_speed, p.threshold
    spacing, max_time, pressure_scale, history_bins = p.spacing, p.max_time, p.pressure_scale, p.history_bins
    pass_features, pass_lookahead, bin_m, passes_scale = p.pass_features, p.pass_lookahead, p.bin_m, p.passes_scale
    n = obs.shape[0]
    buffer = forces.shape[1]
    n_bins = score_grid.shape[1]
    # Each row's (time, channel) samples as one run, both channels per pass: this loop
    # vectorises (about 2x faster than a strided pass per channel), with the same divisions.
    flat = forces.reshape(n, 2 * buffer)
    for i in range(n):
        src = flat[i, 2 * (buffer - window) :]
        for t in range(window):
            obs[i, t] = _clip(src[2 * t] / force_scale, -force_clip, force_clip)
            obs[i, window + t] = _clip(src[2 * t + 1] / force_scale, -force_clip, force_clip)
        if not features:
            continue
        c = 2 * window
        position = robot_state[i, position_col]
        relative = _clip(score[i] / threshold, 0.0, 4.0)
        weight = relative if (relative < 1.0 or relative != relative) else 1.0  # np.minimum
        ahead = np.inf
        behind = np.inf
        for j in range(joints.shape[1]):
            joint = joints[i, j]
            if joint > position:
                ahead = min(ahead, joint - position)
            if joint <= position:
                behind = min(behind, position - joint)
        obs[i, c] = _clip(robot_state[i, speed_col] / max_speed, -1.0, 1.0)
        obs[i, c + 1] = last_command[i]
        obs[i, c + 2] = relative
        obs[i, c + 3] = weight * cos_phi[i]
        obs[i, c + 4] = weight * sin_phi[i]
        obs[i, c + 5] = _clip(recent_score[i] / threshold, 0.0, 4.0)
        obs[i, c + 6] = _clip(position - recent_position[i], -1.0, 1.0)
        obs[i, c + 7] = _clip((spacing if ahead == np.inf else ahead) / spacing, 0.0, 1.0)
        obs[i, c + 8] = _clip((spacing if behind == np.inf else behind) / spacing, 0.0, 1.0)
        length = section_length[i]
        length = _maximum(length, 1e-9)
        obs[i, c + 9] = _clip(position / length, 0.0, 1.0)
        obs[i, c + 10] = _clip(time[i] / max_time, 0.0, 1.0)
        obs[i, c + 11] = _clip(alarm_count[i] / 5.0, 0.0, 1.0)
        obs[i, c + 12] = _clip(pressure[i] / pressure_scale, 0.0, 2.0)
        c += 13
        if history_bins:
            for k in range(-history_bins, history_bins + 1):
                b = current_bin[i] + k
                obs[i, c] = score_grid[i, b] if b >= 0 and b < n_bins else 0.0
                c += 1
        if pass_features:
            for side in (-pass_lookahead, pass_lookahead):
                b = np.int64(np.floor((position + side) / bin_m))
                count = pass_grid[i, b] if b >= 0 and b < n_bins else 0
                obs[i, c] = _clip(count / passes_scale, 0.0, 1.0)
                c += 1


def blank_output(n: int) -> StepOutput:
    """A fresh (uninitialised) reward, flags and info blocks of ``n`` robots."""
    return StepOutput(
        np.empty(n),
        np.empty(n, dtype=bool),
        np.empty(n, dtype=bool),
        np.empty((len(FLOAT_INFO), n)),
        np.empty((len(INT_INFO), n), dtype=np.int64),
        np.empty((len(BOOL_INFO), n), dtype=bool),
    )


__all__ = [
    "BOOL_INFO",
    "FLOAT_INFO",
    "INFO_ORDER",
    "INT_INFO",
    "AlarmOutcome",
    "DecisionDetection",
    "DecisionParams",
    "DecisionSteps",
    "Detection",
    "DetectionParams",
    "ObserveParams",
    "RewardParams",
    "SimArrays",
    "StepOutput",
    "blank_output",
    "decision_ends",
    "decision_logic",
    "detection_step",
    "info_layout",
    "observe_rows",
    "reward_step",
]
