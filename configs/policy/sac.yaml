# SAC speed policy for PipeInspection-v4 (rl-zoo3 style: hyperparameters keyed by env id).
# Train: python train.py policy --config configs/policy/sac.yaml [--set key=value ...]
# Frequencies are in env-steps summed over the n_envs robots; every key is checked.
leakgym/PipeInspection-v4:
  algo: sac
  n_envs: 16
  n_timesteps: 1000000
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: relu
  normalize:
    norm_obs: true
    norm_reward: false
  env_kwargs:
    detector: matched_filter      # or a classifier checkpoint: runs/classifier/best.pt
  learning_rate: 3.0e-4
  buffer_size: 100000
  learning_starts: 20000
  batch_size: 256
  tau: 0.005
  gamma: 0.999
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  eval_freq: 200000
  n_eval_episodes: 16
  save_freq: 200000
  initial_command: 0.6            # start by driving at 0.6 v_max
  seed: 0
  torch_threads: 1
