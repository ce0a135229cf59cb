"""A third-party agent: plain-PyTorch PPO in the manner of CleanRL's ``ppo_continuous_action.py``.

It uses leakgym's public API only: ``gym.make_vec`` of the registered id, the documented
``leakgym.wrappers.cruise_action`` (action 0 is a cruising speed, so a fresh Gaussian
policy moves), Gymnasium's own vector wrappers, and ``leakgym.benchmark`` to enter the
trained agent as a batched callable and write its leaderboard row. Nothing of leakgym's
trainer (``leakgym_agents``) is imported.

    python contrib/cleanrl_ppo.py --seed 0 --total-timesteps 500000
    python contrib/cleanrl_ppo.py --seed 0 --total-timesteps 2048 --sections 4 --detector matched_filter  # smoke

The row goes to ``benchmarks/results/leaderboard/cleanrl-ppo-seed<seed>.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions.normal import Normal

import leakgym  # noqa: F401  (registers the ids)
from leakgym.benchmark.protocol import BenchmarkProtocol, evaluate_agent, leaderboard_row, write_row
from leakgym.wrappers import DEFAULT_ZERO_COMMAND, cruise_action, cruise_command


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-id", default="leakgym/PipeInspection-v4")
    p.add_argument("--detector", default="pretrained", help="the detector in the loop (training and benchmark)")
    p.add_argument("--total-timesteps", type=int, default=500_000)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--num-steps", type=int, default=256)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--num-minibatches", type=int, default=8)
    p.add_argument("--update-epochs", type=int, default=10)
    p.add_argument("--clip-coef", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--zero-command", type=float, default=DEFAULT_ZERO_COMMAND, help="speed command of action 0")
    p.add_argument("--sections", type=int, default=200, help="benchmark sections (200: the protocol)")
    p.add_argument("--out", default="benchmarks/results/leaderboard", help="folder of the leaderboard row")
    p.add_argument("--no-benchmark", action="store_true", help="train only")
    return p.parse_args(argv)


SQRT2 = float(np.sqrt(2.0))


def layer_init(layer, std=SQRT2, bias_const=0.0):
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int):
        super().__init__()
        self.critic = nn.Sequential(
            layer_init(nn.Linear(obs_dim, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 1), std=1.0),
        )
        self.actor_mean = nn.Sequential(
            layer_init(nn.Linear(obs_dim, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, act_dim), std=0.01),
        )
        self.actor_logstd = nn.Parameter(torch.zeros(1, act_dim))

    def get_value(self, x):
        return self.critic(x)

    def get_action_and_value(self, x, action=None):
        mean = self.actor_mean(x)
        std = torch.exp(self.actor_logstd.expand_as(mean))
        probs = Normal(mean, std)
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action).sum(1), probs.entropy().sum(1), self.critic(x)


def make_envs(args):
    # Gymnasium's default NEXT_STEP autoreset (its vector observation wrappers take no other):
    # the step after a done resets that sub-env and ignores the action; train() leaves it out.
    envs = gym.make_vec(
        args.env_id, num_envs=args.num_envs, vectorization_mode="vector_entry_point", detector=args.detector
    )
    envs = cruise_action(envs, args.zero_command)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs = gym.wrappers.vector.ClipAction(envs)
    envs = gym.wrappers.vector.NormalizeObservation(envs)
    envs = gym.wrappers.vector.TransformObservation(envs, lambda obs: np.clip(obs, -10, 10))
    envs = gym.wrappers.vector.NormalizeReward(envs, gamma=args.gamma)
    envs = gym.wrappers.vector.TransformReward(envs, lambda r: np.clip(r, -10, 10))
    return envs


def find_wrapper(env, cls):
    while not isinstance(env, cls):
        env = env.env
    return env


def train(args):
    np.random.seed(args.seed)  # CleanRL's habit; the env's randomness is its own seeded Generators
    torch.manual_seed(args.seed)
    envs = make_envs(args)
    obs_dim = int(np.prod(envs.single_observation_space.shape))
    act_dim = int(np.prod(envs.single_action_space.shape))
    agent = Agent(obs_dim, act_dim)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    batch_size = args.num_envs * args.num_steps
    iterations = max(1, args.total_timesteps // batch_size)

    obs = torch.zeros((args.num_steps, args.num_envs, obs_dim))
    actions = torch.zeros((args.num_steps, args.num_envs, act_dim))
    logprobs = torch.zeros((args.num_steps, args.num_envs))
    rewards = torch.zeros((args.num_steps, args.num_envs))
    dones = torch.zeros((args.num_steps, args.num_envs))
    values = torch.zeros((args.num_steps, args.num_envs))

    # Training sections: the vector env's own streams from seeds 10_000_000 + 100 * seed + i,
    # far from the benchmark's sections.
    next_obs, _ = envs.reset(seed=10_000_000 + 100 * args.seed)
    next_obs = torch.tensor(next_obs, dtype=torch.float32)
    next_done = torch.zeros(args.num_envs)
    start, returns = time.time(), []
    for iteration in range(1, iterations + 1):
        optimizer.param_groups[0]["lr"] = (1.0 - (iteration - 1.0) / iterations) * args.learning_rate
        for step in range(args.num_steps):
            obs[step], dones[step] = next_obs, next_done
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            values[step], actions[step], logprobs[step] = value.flatten(), action, logprob
            next_obs, reward, terminations, truncations, infos = envs.step(action.numpy())
            next_done = torch.tensor(np.logical_or(terminations, truncations), dtype=torch.float32)
            rewards[step] = torch.tensor(reward, dtype=torch.float32)
            next_obs = torch.tensor(next_obs, dtype=torch.float32)
            if "episode" in infos:
                returns.extend(infos["episode"]["r"][infos["_episode"]].tolist())

        with torch.no_grad():
            next_value = agent.get_value(next_obs).reshape(1, -1)
            advantages = torch.zeros_like(rewards)
            lastgaelam = 0
            for t in reversed(range(args.num_steps)):
                nextnonterminal = 1.0 - (next_done if t == args.num_steps - 1 else dones[t + 1])
                nextvalues = next_value if t == args.num_steps - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
                advantages[t] = lastgaelam = delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
            returns_t = advantages + values

        b_obs, b_actions = obs.reshape((-1, obs_dim)), actions.reshape((-1, act_dim))
        b_logprobs, b_advantages = logprobs.reshape(-1), advantages.reshape(-1)
        b_returns = returns_t.reshape(-1)
        # A step whose observation came with a done is NEXT_STEP's reset step (no action taken):
        # it is left out of the update; GAE already cuts the episode before it.
        b_inds = np.flatnonzero(dones.reshape(-1).numpy() == 0)
        for _ in range(args.update_epochs):
            np.random.shuffle(b_inds)
            for mb in np.array_split(b_inds, args.num_minibatches):
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb], b_actions[mb])
                ratio = (newlogprob - b_logprobs[mb]).exp()
                mb_adv = b_advantages[mb]
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_adv * ratio, -mb_adv * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)
                ).mean()
                v_loss = 0.5 * ((newvalue.view(-1) - b_returns[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + v_loss * args.vf_coef
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
        recent = np.mean(returns[-20:]) if returns else float("nan")
        sps = int(iteration * batch_size / (time.time() - start))
        print(f"iteration {iteration}/{iterations}: mean episode return (last 20) {recent:.2f}, {sps} steps/s")
    return agent, find_wrapper(envs, gym.wrappers.vector.NormalizeObservation), envs


def benchmark_callable(agent, normalizer, zero_command):
    """The trained agent as leakgym.benchmark's batched callable: raw observations in, the
    env's speed commands out (the training wrappers' maps, frozen: deterministic mean action)."""
    rms = normalizer.obs_rms
    mean, var, eps = np.asarray(rms.mean), np.asarray(rms.var), normalizer.epsilon

    def act(obs):
        x = np.clip((np.asarray(obs, dtype=np.float64) - mean) / np.sqrt(var + eps), -10, 10)
        with torch.no_grad():
            a = agent.actor_mean(torch.tensor(x, dtype=torch.float32)).numpy()
        return cruise_command(a, zero_command)

    return act


def main(argv=None):
    args = parse_args(argv)
    agent, normalizer, envs = train(args)
    envs.close()
    if args.no_benchmark:
        return 0
    protocol = BenchmarkProtocol(env_id=args.env_id, sections=args.sections, detector=args.detector)
    results = evaluate_agent(benchmark_callable(agent, normalizer, args.zero_command), protocol, batched=True)
    row = leaderboard_row(
        "cleanrl-ppo",
        results,
        protocol,
        training_seed=args.seed,
        kind="third-party",
        description="plain-PyTorch PPO in the CleanRL manner, behind cruise_action (contrib/cleanrl_ppo.py)",
        details={"total_timesteps": args.total_timesteps, "zero_command": args.zero_command},
    )
    path = write_row(row, args.out)
    print(f"benchmark: {row['metrics']} -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
