# v0 physics with the task settings that were called v1 before the v1 physics landed, kept so
# that the evaluation of that task can be rerun:
# python train.py policy --config THIS --out runs/v0_task; python train.py evaluate --policy runs/v0_task
# --episodes 200 --seed 20000.
leakgym/PaperInspection-v0:
  algo: ppo
  n_envs: 32
  n_timesteps: 666667            # as the original run; the baselines do not depend on it
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -2.0
  normalize:
    norm_obs: true
    norm_reward: true
  env_kwargs:
    detector: matched_filter
    episode: {decision_period_s: 0.06}
    observation: {mode: features, history_bins: 3, history_bin_m: 0.1, pass_features: true}
    reward: {miss_timing: passed, miss_margin_m: 0.5}
  residual: true
  learning_rate: 3.0e-4
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.994
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  eval_freq: 100000
  n_eval_episodes: 32
  save_freq: 200000
  seed: 0
  torch_threads: 1
