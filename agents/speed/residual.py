"""Residual speed policies: a learned correction added to the hand-written heuristic's command.

Residual RL (Silver et al. 2018, Johannink et al. 2019) starts reinforcement learning from
a working controller instead of from scratch: the agent's action ``delta`` is added to the
heuristic's command ``h`` and the sum, clipped to [-1, 1], drives the robot,

.. math:: a_t = \\operatorname{clip}(h(o_{\\le t}) + \\delta_\\theta(o_t, h_t), -1, 1).

The agent also sees ``h_t`` (appended to the observation). With the action head
initialised at zero (:func:`zero_action_head`), training starts exactly at the heuristic,
which drives, slows near joints and re-checks; PPO then only has to learn where to deviate.
Without it, PPO on this task drifts to a constant speed (``shared/notes/rl-probe.md``).

:class:`ResidualVecEnv` wraps the SB3 adapter for training; :class:`ResidualPolicy` wraps a
trained model for evaluation. Both run the heuristic on the environment's own observations
and reset its per-robot state at episode starts, so the two see identical inputs.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from .baselines import HeuristicPolicy
from .recurrent import ModelStep

RESIDUAL_FEATURE = "heuristic_command"


def augmented_space(space: spaces.Box) -> spaces.Box:
    """``space`` with the heuristic's command in [-1, 1] appended."""
    low = np.append(space.low, -1.0).astype(np.float32)
    high = np.append(space.high, 1.0).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def zero_action_head(model) -> None:
    """Zero the (recurrent) PPO action head's weights and bias: the initial mean correction is 0."""
    import torch

    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()


class ResidualVecEnv(VecEnvWrapper):
    """SB3 ``VecEnv`` whose action is a correction to the heuristic's command.

    Parameters
    ----------
    venv : VecEnv
        The SB3 adapter (:class:`leakgym.sb3.PipeInspectionSB3VecEnv`), unnormalised.
    heuristic : HeuristicPolicy
        Built for the adapter's config.
    penalty : float
        Subtracted from each reward as ``penalty * delta^2`` (``TrainConfig.residual_penalty``;
        0: the environment's reward as it is).
    """

    def __init__(self, venv, heuristic: HeuristicPolicy, penalty: float = 0.0) -> None:
        super().__init__(venv, observation_space=augmented_space(venv.observation_space))
        self.heuristic = heuristic
        self.penalty = float(penalty)
        self._command = np.zeros((venv.num_envs, 1), dtype=np.float32)
        self._delta: np.ndarray | None = None

    def _augment(self, raw: np.ndarray, starts: np.ndarray) -> np.ndarray:
        self._command, _ = self.heuristic.predict(raw, episode_start=starts)
        return np.concatenate([raw, self._command], axis=1).astype(np.float32)

    def reset(self):
        raw = self.venv.reset()
        return self._augment(raw, np.ones(self.num_envs, dtype=bool))

    def step_async(self, actions: np.ndarray) -> None:
        delta = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, 1)
        self._delta = delta
        self.venv.step_async(np.clip(self._command + delta, -1.0, 1.0))

    def step_wait(self):
        raw, reward, done, infos = self.venv.step_wait()
        if self.penalty:
            reward = (reward - self.penalty * np.square(self._delta[:, 0].astype(np.float64))).astype(reward.dtype)
        for i in np.flatnonzero(done):
            # The heuristic's next command at the terminal observation is not defined (its
            # episode ended); the last one stands in for it in value bootstrapping.
            infos[i]["terminal_observation"] = np.append(infos[i]["terminal_observation"], self._command[i]).astype(
                np.float32
            )
        return self._augment(raw, np.asarray(done, dtype=bool)), reward, done, infos


class ResidualPolicy:
    """A trained residual model behind the baselines' ``predict`` interface.

    Parameters
    ----------
    model : SB3 model
        Trained on :class:`ResidualVecEnv` observations.
    normalizer : callable
        The training run's observation normalisation.
    heuristic : HeuristicPolicy
    name : str
    """

    def __init__(self, model, normalizer, heuristic: HeuristicPolicy, name: str) -> None:
        self.model, self.normalizer, self.heuristic, self.name = model, normalizer, heuristic, name
        self.step = ModelStep(model)  # a recurrent model's LSTM state, reset at episode starts

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float32)
        command, _ = self.heuristic.predict(obs, episode_start=episode_start)
        x = np.concatenate([obs, command], axis=1)
        delta = self.step(self.normalizer(x), episode_start)
        return np.clip(command + delta, -1.0, 1.0).astype(np.float32), None


__all__ = ["RESIDUAL_FEATURE", "ResidualPolicy", "ResidualVecEnv", "augmented_space", "zero_action_head"]
