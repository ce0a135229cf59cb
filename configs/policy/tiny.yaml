# Tiny PPO run for tests: a short pipe, a few thousand env-steps.
leakgym/PipeInspection-v4:
  algo: ppo
  n_envs: 4
  n_timesteps: 2048
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [16]
  normalize: true
  env_kwargs:
    detector: {kind: matched_filter, calibration_samples: 6000, speed_bins: 6}  # quick calibration
    scenario: {section_length: 4.0, joint_spacing: 2.0, start_margin: 0.5, min_feature_gap: 0.3}
    episode: {max_time_s: 8.0}
  n_steps: 128
  batch_size: 128
  n_epochs: 1
  eval_freq: 1024
  n_eval_episodes: 2
  save_freq: 1024
  seed: 0
