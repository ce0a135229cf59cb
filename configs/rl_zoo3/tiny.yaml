# rl-zoo3 hyperparameters made from configs/policy/tiny.yaml by
#   python -m leakgym_agents.speed.zoo configs/policy/tiny.yaml
# (tests/test_rl_zoo3.py keeps it equal to a fresh export). Use:
#   python -m rl_zoo3.train --algo ppo --env leakgym/PipeInspection-v4 --gym-packages leakgym -conf configs/rl_zoo3/tiny.yaml
# Not carried over (leakgym's trainer only): eval_freq, n_eval_episodes, save_freq, initial_command, residual, residual_penalty, pretrain_episodes, pretrain_epochs, seed, device, torch_threads.
leakgym/PipeInspection-v4:
  n_envs: 4
  n_timesteps: 2048
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[16], activation_fn=nn.Tanh, ortho_init=True)
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
    clip_reward: 10.0
  env_kwargs:
    detector:
      kind: matched_filter
      calibration_samples: 6000
      speed_bins: 6
    scenario:
      section_length: 4.0
      joint_spacing: 2.0
      start_margin: 0.5
      min_feature_gap: 0.3
    episode:
      max_time_s: 8.0
  learning_rate: 0.0003
  n_steps: 128
  batch_size: 128
  n_epochs: 1
  gamma: 0.999
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
  normalize_advantage: true
  use_sde: false
  sde_sample_freq: -1
