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
"""

from __future__ import annotations

import math

import numpy as np

from ..detectors.protocol import check_detector
from ..physics import contact
from ..simulator import BatchSimulator
from .config import InspectionConfig

# Scalar observation features after the two force windows, in order.
SCALAR_FEATURES = (
    "speed",               # v / v_max, in [-1, 1]
    "last_command",        # previous normalised action, in [-1, 1]
    "detector_score",      # score / threshold, clipped to [0, 4]
    "detector_cos_phi",    # cos(phi_hat), scaled by min(1, score / threshold)
    "detector_sin_phi",    # sin(phi_hat), scaled likewise
    "recent_peak_score",   # strongest score / threshold in the recent memory, clipped to [0, 4]
    "recent_peak_offset",  # (position - position of that peak) / 1 m, clipped to [-1, 1]
    "next_joint_distance",  # (next joint ahead - position) / joint spacing, clipped to [0, 1]
    "last_joint_distance",  # (position - last joint behind) / joint spacing, clipped to [0, 1]
    "progress",            # position / section length, in [0, 1]
    "time_fraction",       # mission time / time limit, in [0, 1]
    "alarms",              # alarms raised so far / 5, clipped to [0, 1]
    "pressure",            # line pressure / 6 bar, clipped to [0, 2]
)
SCALAR_BOUNDS = {
    "speed": (-1.0, 1.0), "last_command": (-1.0, 1.0), "detector_score": (0.0, 4.0),
    "detector_cos_phi": (-1.0, 1.0), "detector_sin_phi": (-1.0, 1.0), "recent_peak_score": (0.0, 4.0),
    "recent_peak_offset": (-1.0, 1.0), "next_joint_distance": (0.0, 1.0), "last_joint_distance": (0.0, 1.0),
    "progress": (0.0, 1.0), "time_fraction": (0.0, 1.0), "alarms": (0.0, 1.0), "pressure": (0.0, 2.0),
}
REWARD_TERMS = ("reward_time", "reward_found", "reward_false_alarm", "reward_missed")
# Info keys that exist only for robots that raised an alarm this step (NaN elsewhere).
ALARM_KEYS = ("alarm_position", "alarm_phi", "alarm_size", "alarm_phi_error")
_SIX_BAR = 6.0e5


def angle_error(a, b):
    """Absolute wrapped difference of two angles, rad, in [0, pi]."""
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2.0 * np.pi) - np.pi)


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
        self.observation_size = 2 * self.obs_window + len(SCALAR_FEATURES)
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
        self.leak_phi_error[rows] = np.nan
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

    def step(self, actions, active=None):
        """Advance the active robots one control step.

        Returns
        -------
        reward : (N,) float64
        terminated, truncated : (N,) bool
        info : dict of (N,) arrays, including each reward term.
        """
        if active is None:
            active = np.ones(self.n, dtype=bool)
        if not np.all(self.started[active]):
            raise RuntimeError("step() called before reset(): call reset() to start an episode")
        commands = self.check_action(actions)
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
        reward_missed = -rew.missed_penalty * missed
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
        clip = self.config.observation.force_clip
        low = np.concatenate([np.full(2 * self.obs_window, -clip), [SCALAR_BOUNDS[k][0] for k in SCALAR_FEATURES]])
        high = np.concatenate([np.full(2 * self.obs_window, clip), [SCALAR_BOUNDS[k][1] for k in SCALAR_FEATURES]])
        return low.astype(np.float32), high.astype(np.float32)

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
        obs = np.concatenate([window[:, :, 0], window[:, :, 1], scalars], axis=1)
        return obs.astype(np.float32)
