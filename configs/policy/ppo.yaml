# Default PPO speed policy (rl-zoo3 style: hyperparameters keyed by env id).
# Train:    python train.py policy --config configs/policy/ppo.yaml [--set key=value ...]
# Evaluate: python train.py evaluate --policy RUN --episodes 200 --seed 20000
# Residual PPO over the hand-written heuristic (agents/speed/residual.py): the action is a
# correction added to the heuristic's command, starting at zero. Env-steps are decisions of
# PipeInspection-v4 (0.06 s each: 3 control steps); every key is checked.
# Found with benchmarks/sweep_decision_period.py (decision period) and tuning-section runs
# (docs/speed_policies.md, "How the design was chosen"). An 8-trial Optuna search
# (python train.py sweep --config configs/sweep/ppo_search.yaml) found a best trial that did
# not hold up on held-out sections, so these values stay.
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
  n_eval_episodes: 32
  save_freq: 200000
  seed: 0
  torch_threads: 1
