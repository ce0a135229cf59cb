"""Initialisation of a speed policy before reinforcement learning: its initial command, and cloning the heuristic."""

from __future__ import annotations

import math

import numpy as np

from .config import ON_POLICY, TrainConfig
from .envs import _adapter
from .rollout import run_episodes
from .baselines import HeuristicParams, HeuristicPolicy


def set_initial_command(model, algo: str, command: float) -> None:
    """Bias the policy's action head so its initial mean command is ``command``."""
    import torch

    with torch.no_grad():
        if algo in ON_POLICY:
            model.policy.action_net.bias.fill_(command)  # Gaussian mean, clipped to [-1, 1]
        else:
            model.policy.actor.mu.bias.fill_(math.atanh(command))  # SAC squashes with tanh


PRETRAIN_SEED_BASE = 3_000_000
PRETRAIN_NOISE = 0.3  # std of the command noise while collecting demonstrations


def pretrain_from_heuristic(model, cfg: TrainConfig, env, progress: bool = False) -> dict[str, float]:
    r"""Behaviour-clone :class:`~leakgym_agents.speed.baselines.HeuristicPolicy` into a PPO model.

    The heuristic, without re-checks (their mode is internal state that a policy of the
    current observation cannot clone), drives ``cfg.pretrain_episodes`` sections (seeds from
    3e6, disjoint from training and evaluation) with noise added to its commands; the labels
    are its clean commands (noise injection against the clone copying the last command it
    sees in the observation). Their observations set the ``VecNormalize`` statistics; the
    actor's mean is fitted to the heuristic's commands and the critic to the demonstrations'
    discounted returns-to-go (rewards scaled as ``VecNormalize`` will scale them), by
    minimising

    .. math:: \frac{1}{n}\sum_t (\mu_\theta(o_t) - a_t)^2 + (V_\phi(o_t) - G_t)^2,
              \quad G_t = \sum_{k \ge 0} \gamma^k \tilde r_{t+k}.

    Reinforcement learning then starts from an adaptive policy and a critic that already
    values it. Returns the final losses.
    """
    import torch

    adapter = _adapter(env)
    episodes = cfg.pretrain_episodes
    gamma = cfg.hyperparams.gamma
    steps: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    seeds = PRETRAIN_SEED_BASE + 1000 * cfg.seed + np.arange(episodes)
    teacher = HeuristicPolicy(adapter.config, HeuristicParams(rechecks=False))
    noise_rng = np.random.default_rng(cfg.seed)

    class NoisyTeacher:
        """The teacher's commands plus white noise: the observation holds the last command,
        and without the noise a clone learns to repeat it instead of reading the pipe map."""

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            action, _ = teacher.predict(observation)
            noise = PRETRAIN_NOISE * noise_rng.standard_normal(action.shape)
            return np.clip(action + noise, -1.0, 1.0).astype(np.float32), None

    def record(obs, actions, reward, active, done):
        label, _ = teacher.predict(obs)  # memoryless teacher: the clean command for obs
        steps.append((obs.copy(), label[:, 0].astype(np.float64), reward.copy(), active, done))

    run_episodes(
        adapter.config,
        adapter.detector,
        NoisyTeacher(),
        seeds,
        on_step=record,
        progress=progress,
        desc="heuristic demonstrations",
    )
    obs = np.stack([s[0] for s in steps])  # (T, E, D)
    act = np.stack([s[1] for s in steps])
    rew = np.stack([s[2] for s in steps])
    active = np.stack([s[3] for s in steps])
    # Returns-to-go per episode (rewards after an episode's end are zero: it is inactive).
    returns = np.zeros_like(rew)
    running = np.zeros(episodes)
    for t in range(rew.shape[0] - 1, -1, -1):
        running = rew[t] + gamma * running * active[t]
        returns[t] = running
    # The reward scale VecNormalize uses: the std of the running discounted return.
    forward = np.zeros(episodes)
    discounted = []
    for t in range(rew.shape[0]):
        forward = forward * gamma + rew[t]
        discounted.append(forward[active[t]].copy())
    discounted = np.concatenate(discounted)
    o, a, g = obs[active], act[active], returns[active]
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        if vec_normalize.norm_obs:
            vec_normalize.obs_rms.mean = o.mean(axis=0).astype(np.float64)
            vec_normalize.obs_rms.var = o.var(axis=0).astype(np.float64)
            vec_normalize.obs_rms.count = float(o.shape[0])
        vec_normalize.ret_rms.mean = np.float64(discounted.mean())
        vec_normalize.ret_rms.var = np.float64(discounted.var())
        vec_normalize.ret_rms.count = float(discounted.size)
        o = vec_normalize.normalize_obs(o.astype(np.float32))
        if vec_normalize.norm_reward:
            g = g / np.sqrt(vec_normalize.ret_rms.var + vec_normalize.epsilon)
    policy = model.policy
    device = policy.device
    o_t = torch.as_tensor(o, dtype=torch.float32, device=device)
    a_t = torch.as_tensor(a, dtype=torch.float32, device=device)[:, None]
    g_t = torch.as_tensor(g, dtype=torch.float32, device=device)[:, None]
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(cfg.seed)
    n = o_t.shape[0]
    batch = min(1024, n)
    losses = {"actor": float("nan"), "critic": float("nan")}
    for _ in range(cfg.pretrain_epochs):
        order = torch.randperm(n, generator=generator)
        for start in range(0, n, batch):
            idx = order[start : start + batch]
            features = policy.extract_features(o_t[idx])
            if isinstance(features, tuple):  # separate actor and critic feature extractors
                latent_pi, latent_vf = (
                    policy.mlp_extractor.forward_actor(features[0]),
                    policy.mlp_extractor.forward_critic(features[1]),
                )
            else:
                latent_pi, latent_vf = policy.mlp_extractor(features)
            actor = torch.mean((policy.action_net(latent_pi) - a_t[idx]) ** 2)
            critic = torch.mean((policy.value_net(latent_vf) - g_t[idx]) ** 2)
            optimizer.zero_grad()
            (actor + critic).backward()
            optimizer.step()
            losses = {"actor": actor.item(), "critic": critic.item()}
    return losses
