# rl-zoo3 hyperparameters made from configs/policy/ppo.yaml by
#   python -m leakgym_agents.speed.zoo configs/policy/ppo.yaml
# (tests/test_rl_zoo3.py keeps it equal to a fresh export). Use:
#   python -m rl_zoo3.train --algo ppo --env leakgym/PipeInspection-v4 --gym-packages leakgym -conf configs/rl_zoo3/ppo.yaml
# Not carried over (leakgym's trainer only): eval_freq, n_eval_episodes, save_freq, initial_command, residual, residual_penalty, pretrain_episodes, pretrain_epochs, seed, device, torch_threads.
leakgym/PipeInspection-v4:
  n_envs: 32
  n_timesteps: 666667
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-2.0,
    ortho_init=True)
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
    clip_reward: 10.0
  env_kwargs:
    detector: matched_filter
  learning_rate: 0.0003
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.994
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
  normalize_advantage: true
  use_sde: false
  sde_sample_freq: -1
