"""The batched inspection task: N robots, their detectors, alarms, rewards and observations.

This is the one implementation of ``PipeInspection-v0``'s episode logic. The single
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
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..angles import angle_error
from ..detectors.protocol import check_detector
from ..physics import contact
from ..simulator import BatchSimulator
from .config import InspectionConfig
from .state import InspectionState
from .layout import (PASSES_SCALE, SCALAR_BOUNDS, SCALAR_FEATURES, SCORE_HISTORY_MAX,  # noqa: F401 (re-exported)
                     feature_names, observation_bounds, observation_size)

REWARD_TERMS = ("reward_time", "reward_found", "reward_false_alarm", "reward_missed")
# Info keys summed over a decision's control steps.
_SUMMED = (*REWARD_TERMS, "missed")
# Info keys that exist only for robots that raised an alarm this step (NaN elsewhere).
ALARM_KEYS = ("alarm_position", "alarm_phi", "alarm_size", "alarm_phi_error")
_SIX_BAR = 6.0e5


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
        self.n_bins = int(math.ceil(config.scenario.section_length / self.bin_m)) + 1 if self.track_grid else 1
        self.state = InspectionState.fresh(n, buffer=self.buffer_len, leaks=self.max_leaks,
                                           joints=self.max_joints, bins=self.n_bins)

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
        if not np.all(np.isfinite(actions)):
            raise ValueError(f"action must be finite, got {actions.tolist()}")
        return np.clip(actions, -1.0, 1.0)

    def _bin(self, position: np.ndarray) -> np.ndarray:
        """Position bin of the score/pass grids (positions off the section clip to its ends)."""
        return np.clip(np.floor(position / self.bin_m).astype(np.int64), 0, self.n_bins - 1)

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
        if active is None:
            active = np.ones(self.n, dtype=bool)
        if not np.all(self.state.started[active]):
            raise RuntimeError("step() called before reset(): call reset() to start an episode")
        commands = self.check_action(actions)
        if self.decision_steps == 1:
            return self._control_step(commands, active)
        live = np.array(active, dtype=bool)
        reward, terminated, truncated, info = self._control_step(commands, live)
        for _ in range(self.decision_steps - 1):
            live = live & ~(terminated | truncated)
            if not live.any():
                break
            r, term, trunc, step_info = self._control_step(commands, live)
            reward = reward + r
            terminated, truncated = terminated | term, truncated | trunc
            alarm = step_info["alarm"]
            everyone = bool(live.all())
            for key, value in step_info.items():
                if key in _SUMMED:
                    info[key] = info[key] + value
                elif key == "alarm":
                    info[key] = info[key] | value
                elif key in ALARM_KEYS or key == "alarm_matched":
                    info[key] = np.where(alarm, value, info[key])
                else:
                    info[key] = value if everyone else np.where(live, value, info[key])
        return reward, terminated, truncated, info

    def _control_step(self, commands: np.ndarray, active: np.ndarray):
        """Advance the active robots one control step (``commands`` already checked)."""
        cfg, rew, ep, st = self.config, self.config.reward, self.config.episode, self.state
        previous_speed = self.sim.speed
        out = self.sim.step(commands, active)
        rows = np.flatnonzero(active)
        # Shift the rolling windows of the active rows by one control step.
        st.push_samples(rows, out.forces, out.kinematics[..., 0], out.kinematics[..., 1])
        time = self.sim.time
        detection = self.detector.score_windows(
            st.forces[:, -self.det_window:], st.speeds[:, -self.det_window:], self.sim.pressure)
        score = np.where(active, np.asarray(detection.score, dtype=np.float64), 0.0)
        lag = np.clip(np.asarray(detection.lag, dtype=np.int64), 0, self.det_window - 1)
        event_position = st.positions[np.arange(self.n), self.buffer_len - self.det_window + lag]
        threshold = float(self.detector.threshold)
        st.score = score
        if self.track_grid:
            rel = np.clip(score / threshold, 0.0, SCORE_HISTORY_MAX)
            where = self._bin(event_position)
            st.score_grid[rows, where[rows]] = np.maximum(st.score_grid[rows, where[rows]], rel[rows])
            now = self._bin(self.sim.position)
            moved = rows[now[rows] != st.current_bin[rows]]
            st.pass_grid[moved, now[moved]] += 1
            st.current_bin[rows] = now[rows]
        st.phi_hat = np.asarray(detection.phi, dtype=np.float64) % (2.0 * np.pi)
        # Remember the strongest recent response, above threshold or not (for re-checks).
        memory_over = time - st.recent_peak_time > cfg.observation.recent_peak_memory_s
        stronger = active & ((score > st.recent_peak_score) | memory_over)
        st.recent_peak_score = np.where(stronger, score, st.recent_peak_score)
        st.recent_peak_position = np.where(stronger, event_position, st.recent_peak_position)
        st.recent_peak_time = np.where(stronger, time, st.recent_peak_time)
        # Alarm state machine.
        above = active & (score >= threshold)
        start = above & ~st.armed
        better = (above & (score > st.peak_score)) | start
        st.armed_time = np.where(start, time, st.armed_time)
        st.peak_score = np.where(better, score, st.peak_score)
        st.peak_phi = np.where(better, st.phi_hat, st.peak_phi)
        st.peak_size = np.where(better, np.asarray(detection.size, dtype=np.float64), st.peak_size)
        st.peak_position = np.where(better, event_position, st.peak_position)
        st.armed |= start
        raise_alarm = active & st.armed & (~above | (time - st.armed_time >= ep.alarm_hold_max_s))
        info = self._alarms(raise_alarm)
        st.armed &= ~raise_alarm
        st.peak_score = np.where(raise_alarm, 0.0, st.peak_score)
        # Rewards and episode end.
        position = self.sim.position
        terminated = active & (position >= self.sim.section_length)
        truncated = active & ~terminated & (time >= ep.max_time_s - 1e-9)
        done = terminated | truncated
        missed = np.where(done, st.leak_count - st.leak_found.sum(axis=1), 0)
        reward_time = np.where(active, -rew.time_cost_per_s * self.dt, 0.0)
        if rew.miss_timing == "episode_end":
            reward_missed = -rew.missed_penalty * missed
        else:
            reward_missed = rew.missed_penalty * self._timed_misses(position, active, done)
        reward = reward_time + info["reward_found"] + info["reward_false_alarm"] + reward_missed
        st.episode_return += reward
        speed = self.sim.speed
        st.reversals += active & (np.sign(speed) * np.sign(previous_speed) < 0)
        st.last_command = np.where(active, commands, st.last_command)
        info.update(
            reward_time=reward_time, reward_missed=reward_missed.astype(np.float64),
            position=position, speed=speed, time=time.copy(), detector_score=score.copy(),
            detector_phi=st.phi_hat.copy(), leaks_found=st.leak_found.sum(axis=1),
            leaks_total=st.leak_count.copy(), false_alarms=st.false_alarms.copy(),
            alarms=st.alarm_count.copy(), rechecks=st.rechecks.copy(), reversals=st.reversals.copy(),
            missed=missed.astype(np.int64), episode_return=st.episode_return.copy(),
        )
        return reward, terminated, truncated, info

    def _timed_misses(self, position: np.ndarray, active: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Refunds minus charges of ``reward.miss_timing = "passed"``, in units of the penalty.

        A leak not found is charged once the robot is ``match_tolerance + miss_margin_m``
        past it; finding a charged leak refunds it; at the episode's end every leak still
        neither found nor charged is charged. So each leak never found is charged exactly
        once and each leak found nets zero, as with ``"episode_end"``.
        """
        st = self.state
        present = ~np.isnan(st.leak_position)
        reach = st.leak_position + self.config.episode.match_tolerance + self.config.reward.miss_margin_m
        with np.errstate(invalid="ignore"):
            passed = present & (position[:, None] > reach)
        charge = active[:, None] & present & ~st.leak_found & ~st.miss_charged & (passed | done[:, None])
        refund = active[:, None] & st.leak_found & st.miss_charged
        st.miss_charged = (st.miss_charged | charge) & ~refund
        net = refund.sum(axis=1) - charge.sum(axis=1)
        st.miss_charged[done] = False
        return net.astype(np.float64)

    def _alarms(self, raise_alarm: np.ndarray) -> dict[str, np.ndarray]:
        rew, tol, st = self.config.reward, self.config.episode.match_tolerance, self.state
        found_reward = np.zeros(self.n)
        false_reward = np.zeros(self.n)
        matched = np.zeros(self.n, dtype=bool)
        phi_error = np.full(self.n, np.nan)
        for row in np.flatnonzero(raise_alarm):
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
        return dict(
            reward_found=found_reward, reward_false_alarm=false_reward, alarm=raise_alarm.copy(),
            alarm_position=np.where(raise_alarm, st.peak_position, np.nan),
            alarm_phi=np.where(raise_alarm, st.peak_phi, np.nan),
            alarm_size=np.where(raise_alarm, st.peak_size, np.nan),
            alarm_matched=matched, alarm_phi_error=phi_error,
        )

    # -- observations -----------------------------------------------------------------
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return observation_bounds(self.config)

    def observe(self) -> np.ndarray:
        """Fresh (N, observation_size) float32 observations of every robot."""
        cfg, st = self.config, self.state
        obs_cfg = cfg.observation
        mode = obs_cfg.mode
        # Written straight into the float32 array (the same values as concatenating float64
        # parts and casting, with fewer passes over the traces).
        obs = np.empty((self.n, self.observation_size), dtype=np.float32)
        w = self.obs_window
        traces = 0 if mode == "features" else 2 * w
        if traces:
            scaled = np.empty((self.n, w))
            for channel in range(2):
                np.divide(st.forces[:, -w:, channel], obs_cfg.force_scale, out=scaled)
                np.clip(scaled, -obs_cfg.force_clip, obs_cfg.force_clip, out=scaled)
                obs[:, channel * w:(channel + 1) * w] = scaled
            if mode == "traces":
                return obs
        position = self.sim.position
        threshold = float(self.detector.threshold)
        relative = np.clip(st.score / threshold, 0.0, 4.0)
        weight = np.minimum(relative, 1.0)
        spacing = cfg.scenario.joint_spacing
        ahead = np.where(st.joints > position[:, None], st.joints - position[:, None], np.inf)
        behind = np.where(st.joints <= position[:, None], position[:, None] - st.joints, np.inf)
        next_joint = np.clip(np.nan_to_num(ahead.min(axis=1, initial=np.inf), posinf=spacing) / spacing, 0, 1)
        last_joint = np.clip(np.nan_to_num(behind.min(axis=1, initial=np.inf), posinf=spacing) / spacing, 0, 1)
        scalars = np.stack([
            np.clip(self.sim.speed / cfg.robot.max_speed, -1.0, 1.0),
            st.last_command,
            relative,
            weight * np.cos(st.phi_hat),
            weight * np.sin(st.phi_hat),
            np.clip(st.recent_peak_score / threshold, 0.0, 4.0),
            np.clip(position - st.recent_peak_position, -1.0, 1.0),
            next_joint,
            last_joint,
            np.clip(position / self.sim.section_length.clip(min=1e-9), 0.0, 1.0),
            np.clip(self.sim.time / cfg.episode.max_time_s, 0.0, 1.0),
            np.clip(st.alarm_count / 5.0, 0.0, 1.0),
            np.clip(self.sim.pressure / _SIX_BAR, 0.0, 2.0),
        ], axis=1)
        parts = [scalars]
        rows = np.arange(self.n)[:, None]
        if self.history_bins:
            idx = st.current_bin[:, None] + np.arange(-self.history_bins, self.history_bins + 1)
            inside = (idx >= 0) & (idx < self.n_bins)
            parts.append(np.where(inside, st.score_grid[rows, np.clip(idx, 0, self.n_bins - 1)], 0.0))
        if obs_cfg.pass_features:
            spots = position[:, None] + np.array([-1.0, 1.0]) * obs_cfg.pass_lookahead_m
            idx = np.floor(spots / self.bin_m).astype(np.int64)
            inside = (idx >= 0) & (idx < self.n_bins)
            count = np.where(inside, st.pass_grid[rows, np.clip(idx, 0, self.n_bins - 1)], 0)
            parts.append(np.clip(count / PASSES_SCALE, 0.0, 1.0))
        column = traces
        for part in parts:
            obs[:, column:column + part.shape[1]] = part
            column += part.shape[1]
        assert column == self.observation_size
        return obs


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
