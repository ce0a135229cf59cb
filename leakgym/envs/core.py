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

import math

import numpy as np

from ..angles import angle_error
from ..detectors.protocol import check_detector
from ..physics import contact
from ..simulator import BatchSimulator
from .config import InspectionConfig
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
        # Per robot and position bin: strongest response located there, and entries into it.
        self.score_grid = np.zeros((n, self.n_bins))
        self.pass_grid = np.zeros((n, self.n_bins), dtype=np.int64)
        self.current_bin = np.zeros(n, dtype=np.int64)
        self.miss_charged = np.zeros((n, self.max_leaks), dtype=bool)
        self.forces = np.zeros((n, self.buffer_len, 2))
        self.positions = np.zeros((n, self.buffer_len))
        self.speeds = np.zeros((n, self.buffer_len))
        self.last_command = np.zeros(n)
        self.score = np.zeros(n)
        self.phi_hat = np.zeros(n)
        self.armed = np.zeros(n, dtype=bool)
        self.armed_time = np.zeros(n)
        self.peak_score = np.zeros(n)
        self.peak_phi = np.zeros(n)
        self.peak_size = np.zeros(n)
        self.peak_position = np.zeros(n)
        self.recent_peak_score = np.zeros(n)
        self.recent_peak_position = np.zeros(n)
        self.recent_peak_time = np.full(n, -np.inf)
        self.leak_position = np.full((n, self.max_leaks), np.nan)
        self.leak_phi = np.zeros((n, self.max_leaks))
        self.leak_found = np.zeros((n, self.max_leaks), dtype=bool)
        self.leak_phi_error = np.full((n, self.max_leaks), np.nan)
        self.leak_count = np.zeros(n, dtype=np.int64)
        self.joints = np.full((n, self.max_joints), np.nan)
        self.alarm_count = np.zeros(n, dtype=np.int64)
        self.false_alarms = np.zeros(n, dtype=np.int64)
        self.rechecks = np.zeros(n, dtype=np.int64)
        self.reversals = np.zeros(n, dtype=np.int64)
        self.episode_return = np.zeros(n)
        self.started = np.zeros(n, dtype=bool)

    # -- episodes ---------------------------------------------------------------------
    def reset_rows(self, rows, rngs) -> None:
        """Start new episodes in ``rows``, drawing each scenario from the matching Generator."""
        for row, rng in zip(rows, rngs):
            scenario = self.config.simulator.sample_scenario(rng)
            self.sim.load(int(row), scenario)
            leaks = scenario.leaks
            k = leaks.shape[0]
            self.leak_position[row] = np.nan
            self.leak_position[row, :k] = leaks[:, contact.COL_POSITION]
            self.leak_phi[row] = 0.0
            self.leak_phi[row, :k] = leaks[:, contact.COL_PHI]
            self.leak_count[row] = k
            self.joints[row] = np.nan
            self.joints[row, : scenario.joint_positions.size] = scenario.joint_positions
        rows = np.asarray(list(rows), dtype=np.int64)
        for array in (self.forces, self.positions, self.speeds, self.last_command, self.score, self.phi_hat,
                      self.armed_time, self.peak_score, self.peak_phi, self.peak_size, self.peak_position,
                      self.recent_peak_score, self.recent_peak_position, self.episode_return):
            array[rows] = 0.0
        self.recent_peak_time[rows] = -np.inf
        self.armed[rows] = False
        self.leak_found[rows] = False
        self.miss_charged[rows] = False
        self.leak_phi_error[rows] = np.nan
        self.score_grid[rows] = 0.0
        self.pass_grid[rows] = 0
        self.current_bin[rows] = 0
        self.pass_grid[rows, 0] = 1
        for counter in (self.alarm_count, self.false_alarms, self.rechecks, self.reversals):
            counter[rows] = 0
        self.started[rows] = True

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
        if not np.all(self.started[active]):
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
            for key, value in step_info.items():
                if key in _SUMMED:
                    info[key] = info[key] + value
                elif key == "alarm":
                    info[key] = info[key] | value
                elif key in ALARM_KEYS or key == "alarm_matched":
                    info[key] = np.where(alarm, value, info[key])
                else:
                    info[key] = np.where(live, value, info[key])
        return reward, terminated, truncated, info

    def _control_step(self, commands: np.ndarray, active: np.ndarray):
        """Advance the active robots one control step (``commands`` already checked)."""
        cfg, rew, ep = self.config, self.config.reward, self.config.episode
        previous_speed = self.sim.speed
        out = self.sim.step(commands, active)
        s = out.forces.shape[1]
        rows = np.flatnonzero(active)
        # Shift the rolling windows of the active rows by one control step.
        for buffer, new in ((self.forces, out.forces), (self.positions, out.kinematics[..., 0]),
                            (self.speeds, out.kinematics[..., 1])):
            buffer[rows, :-s] = buffer[rows, s:]
            buffer[rows, -s:] = new[rows]
        time = self.sim.time
        detection = self.detector.score_windows(
            self.forces[:, -self.det_window:], self.speeds[:, -self.det_window:], self.sim.pressure)
        score = np.where(active, np.asarray(detection.score, dtype=np.float64), 0.0)
        lag = np.clip(np.asarray(detection.lag, dtype=np.int64), 0, self.det_window - 1)
        event_position = self.positions[np.arange(self.n), self.buffer_len - self.det_window + lag]
        threshold = float(self.detector.threshold)
        self.score = score
        if self.track_grid:
            rel = np.clip(score / threshold, 0.0, SCORE_HISTORY_MAX)
            where = self._bin(event_position)
            self.score_grid[rows, where[rows]] = np.maximum(self.score_grid[rows, where[rows]], rel[rows])
            now = self._bin(self.sim.position)
            moved = rows[now[rows] != self.current_bin[rows]]
            self.pass_grid[moved, now[moved]] += 1
            self.current_bin[rows] = now[rows]
        self.phi_hat = np.asarray(detection.phi, dtype=np.float64) % (2.0 * np.pi)
        # Remember the strongest recent response, above threshold or not (for re-checks).
        memory_over = time - self.recent_peak_time > cfg.observation.recent_peak_memory_s
        stronger = active & ((score > self.recent_peak_score) | memory_over)
        self.recent_peak_score = np.where(stronger, score, self.recent_peak_score)
        self.recent_peak_position = np.where(stronger, event_position, self.recent_peak_position)
        self.recent_peak_time = np.where(stronger, time, self.recent_peak_time)
        # Alarm state machine.
        above = active & (score >= threshold)
        start = above & ~self.armed
        better = (above & (score > self.peak_score)) | start
        self.armed_time = np.where(start, time, self.armed_time)
        self.peak_score = np.where(better, score, self.peak_score)
        self.peak_phi = np.where(better, self.phi_hat, self.peak_phi)
        self.peak_size = np.where(better, np.asarray(detection.size, dtype=np.float64), self.peak_size)
        self.peak_position = np.where(better, event_position, self.peak_position)
        self.armed |= start
        raise_alarm = active & self.armed & (~above | (time - self.armed_time >= ep.alarm_hold_max_s))
        info = self._alarms(raise_alarm)
        self.armed &= ~raise_alarm
        self.peak_score = np.where(raise_alarm, 0.0, self.peak_score)
        # Rewards and episode end.
        position = self.sim.position
        terminated = active & (position >= self.sim.section_length)
        truncated = active & ~terminated & (time >= ep.max_time_s - 1e-9)
        done = terminated | truncated
        missed = np.where(done, self.leak_count - self.leak_found.sum(axis=1), 0)
        reward_time = np.where(active, -rew.time_cost_per_s * self.dt, 0.0)
        if rew.miss_timing == "episode_end":
            reward_missed = -rew.missed_penalty * missed
        else:
            reward_missed = rew.missed_penalty * self._timed_misses(position, active, done)
        reward = reward_time + info["reward_found"] + info["reward_false_alarm"] + reward_missed
        self.episode_return += reward
        speed = self.sim.speed
        self.reversals += active & (np.sign(speed) * np.sign(previous_speed) < 0)
        self.last_command = np.where(active, commands, self.last_command)
        info.update(
            reward_time=reward_time, reward_missed=reward_missed.astype(np.float64),
            position=position, speed=speed, time=time.copy(), detector_score=score.copy(),
            detector_phi=self.phi_hat.copy(), leaks_found=self.leak_found.sum(axis=1),
            leaks_total=self.leak_count.copy(), false_alarms=self.false_alarms.copy(),
            alarms=self.alarm_count.copy(), rechecks=self.rechecks.copy(), reversals=self.reversals.copy(),
            missed=missed.astype(np.int64), episode_return=self.episode_return.copy(),
        )
        return reward, terminated, truncated, info

    def _timed_misses(self, position: np.ndarray, active: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Refunds minus charges of ``reward.miss_timing = "passed"``, in units of the penalty.

        A leak not found is charged once the robot is ``match_tolerance + miss_margin_m``
        past it; finding a charged leak refunds it; at the episode's end every leak still
        neither found nor charged is charged. So each leak never found is charged exactly
        once and each leak found nets zero, as with ``"episode_end"``.
        """
        present = ~np.isnan(self.leak_position)
        reach = self.leak_position + self.config.episode.match_tolerance + self.config.reward.miss_margin_m
        with np.errstate(invalid="ignore"):
            passed = present & (position[:, None] > reach)
        charge = active[:, None] & present & ~self.leak_found & ~self.miss_charged & (passed | done[:, None])
        refund = active[:, None] & self.leak_found & self.miss_charged
        self.miss_charged = (self.miss_charged | charge) & ~refund
        net = refund.sum(axis=1) - charge.sum(axis=1)
        self.miss_charged[done] = False
        return net.astype(np.float64)

    def _alarms(self, raise_alarm: np.ndarray) -> dict[str, np.ndarray]:
        rew, tol = self.config.reward, self.config.episode.match_tolerance
        found_reward = np.zeros(self.n)
        false_reward = np.zeros(self.n)
        matched = np.zeros(self.n, dtype=bool)
        phi_error = np.full(self.n, np.nan)
        for row in np.flatnonzero(raise_alarm):
            self.alarm_count[row] += 1
            distance = np.abs(self.leak_position[row] - self.peak_position[row])
            candidates = np.where(~self.leak_found[row] & (distance <= tol), distance, np.inf)
            k = int(np.argmin(candidates))
            if np.isfinite(candidates[k]):
                error = float(angle_error(self.peak_phi[row], self.leak_phi[row, k]))
                self.leak_found[row, k] = True
                self.leak_phi_error[row, k] = error
                scale = math.radians(rew.phi_accuracy_scale_deg)
                found_reward[row] = rew.found_reward + rew.phi_accuracy_reward * math.exp(-((error / scale) ** 2))
                matched[row] = True
                phi_error[row] = error
            elif np.any(distance <= tol):
                self.rechecks[row] += 1
            else:
                self.false_alarms[row] += 1
                false_reward[row] = -rew.false_alarm_penalty
        return dict(
            reward_found=found_reward, reward_false_alarm=false_reward, alarm=raise_alarm.copy(),
            alarm_position=np.where(raise_alarm, self.peak_position, np.nan),
            alarm_phi=np.where(raise_alarm, self.peak_phi, np.nan),
            alarm_size=np.where(raise_alarm, self.peak_size, np.nan),
            alarm_matched=matched, alarm_phi_error=phi_error,
        )

    # -- observations -----------------------------------------------------------------
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return observation_bounds(self.config)

    def observe(self) -> np.ndarray:
        """Fresh (N, observation_size) float32 observations of every robot."""
        cfg = self.config
        obs_cfg = cfg.observation
        window = self.forces[:, -self.obs_window:] / obs_cfg.force_scale
        window = np.clip(window, -obs_cfg.force_clip, obs_cfg.force_clip)
        position = self.sim.position
        threshold = float(self.detector.threshold)
        relative = np.clip(self.score / threshold, 0.0, 4.0)
        weight = np.minimum(relative, 1.0)
        spacing = cfg.scenario.joint_spacing
        ahead = np.where(self.joints > position[:, None], self.joints - position[:, None], np.inf)
        behind = np.where(self.joints <= position[:, None], position[:, None] - self.joints, np.inf)
        next_joint = np.clip(np.nan_to_num(ahead.min(axis=1, initial=np.inf), posinf=spacing) / spacing, 0, 1)
        last_joint = np.clip(np.nan_to_num(behind.min(axis=1, initial=np.inf), posinf=spacing) / spacing, 0, 1)
        scalars = np.stack([
            np.clip(self.sim.speed / cfg.robot.max_speed, -1.0, 1.0),
            self.last_command,
            relative,
            weight * np.cos(self.phi_hat),
            weight * np.sin(self.phi_hat),
            np.clip(self.recent_peak_score / threshold, 0.0, 4.0),
            np.clip(position - self.recent_peak_position, -1.0, 1.0),
            next_joint,
            last_joint,
            np.clip(position / self.sim.section_length.clip(min=1e-9), 0.0, 1.0),
            np.clip(self.sim.time / cfg.episode.max_time_s, 0.0, 1.0),
            np.clip(self.alarm_count / 5.0, 0.0, 1.0),
            np.clip(self.sim.pressure / _SIX_BAR, 0.0, 2.0),
        ], axis=1)
        mode = obs_cfg.mode
        if mode == "traces":
            return np.concatenate([window[:, :, 0], window[:, :, 1]], axis=1).astype(np.float32)
        parts = [scalars]
        rows = np.arange(self.n)[:, None]
        if self.history_bins:
            idx = self.current_bin[:, None] + np.arange(-self.history_bins, self.history_bins + 1)
            inside = (idx >= 0) & (idx < self.n_bins)
            parts.append(np.where(inside, self.score_grid[rows, np.clip(idx, 0, self.n_bins - 1)], 0.0))
        if obs_cfg.pass_features:
            spots = position[:, None] + np.array([-1.0, 1.0]) * obs_cfg.pass_lookahead_m
            idx = np.floor(spots / self.bin_m).astype(np.int64)
            inside = (idx >= 0) & (idx < self.n_bins)
            count = np.where(inside, self.pass_grid[rows, np.clip(idx, 0, self.n_bins - 1)], 0)
            parts.append(np.clip(count / PASSES_SCALE, 0.0, 1.0))
        if mode == "features":
            obs = np.concatenate(parts, axis=1)
        else:
            obs = np.concatenate([window[:, :, 0], window[:, :, 1], *parts], axis=1)
        return obs.astype(np.float32)
