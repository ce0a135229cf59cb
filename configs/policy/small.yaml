# Small PPO speed policy for the quickstart (a few minutes on 2 cores).
# Train: python train.py policy --config configs/policy/small.yaml [--set key=value ...]
# Residual PPO over the heuristic on PipeInspection-v4 (as configs/policy/ppo.yaml, half the
# budget). Env-steps are decisions (0.06 s each); every key is checked.
leakgym/PipeInspection-v4:
  algo: ppo
  n_envs: 32
  n_timesteps: 333334            # decisions: 1M control steps
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -2.0
  normalize:
    norm_obs: true
    norm_reward: true
  env_kwargs:
    detector: matched_filter      # or a classifier checkpoint: runs/classifier/best.pt
  residual: true
  learning_rate: 3.0e-4
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.994                  # 0.99 per 0.1 s: a discount horizon of about 10 s
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  eval_freq: 100000
  n_eval_episodes: 16
  save_freq: 100000
  seed: 0
  torch_threads: 1
