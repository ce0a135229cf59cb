# Small PPO on PaperInspection-v0: the quickstart's policy before v1.
# The configuration of the earlier figures (PaperInspection-v0: the paper physics and task), kept so
# that they can be rerun: python train.py --profile v0
leakgym/PaperInspection-v0:
  algo: ppo
  n_envs: 16
  n_timesteps: 500000
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0
  normalize:
    norm_obs: true
    norm_reward: true
  env_kwargs:
    detector: matched_filter      # or a classifier checkpoint: runs/classifier/best.pt
  learning_rate: 3.0e-4
  n_steps: 512
  batch_size: 1024
  n_epochs: 5
  gamma: 0.999
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  eval_freq: 100000
  n_eval_episodes: 16
  save_freq: 250000
  initial_command: 0.6           # start by driving at 0.6 v_max
  seed: 0
  torch_threads: 1
