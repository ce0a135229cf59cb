# PPO speed policy with the shipped LeakNet in the loop: configs/policy/ppo.yaml with the
# detector set to the shipped LeakNet and a third of the learning rate.
# Train:    python train.py policy --config configs/policy/ppo_leaknet.yaml [--set key=value ...]
# Evaluate: python train.py evaluate --policy RUN --episodes 200 --seed 20000
# Why the lower rate: with LeakNet in the loop an episode's return hangs on a few finds, and on
# the tuning sections 5000-5199 lr 1e-4 put more training seeds above the heuristic, with a
# higher IQM over seeds, than 3e-4. With the matched filter it is the other way round, so
# ppo.yaml keeps 3e-4 (seed sweeps on v1 before 0.2.0: configs/sweep/ppo_seeds_leaknet.yaml).
leakgym/PipeInspection-v4:
  algo: ppo
  n_envs: 32
  n_timesteps: 666667            # decisions: 2M control steps, 40 000 s of simulated inspection
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -2.0
  normalize:
    norm_obs: true
    norm_reward: true
  env_kwargs:
    detector: pretrained          # the shipped LeakNet (leakgym/pretrained/leaknet.pt)
  residual: true
  learning_rate: 1.0e-4
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.994                  # 0.99 per 0.1 s: a discount horizon of about 10 s
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  eval_freq: 100000
  n_eval_episodes: 32
  save_freq: 200000
  seed: 0
  torch_threads: 1
