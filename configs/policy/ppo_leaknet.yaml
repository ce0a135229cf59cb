# PPO speed policy with the shipped LeakNet in the loop: configs/policy/ppo.yaml with the
# detector set to the shipped LeakNet and a third of the learning rate.
# Train:    python train.py policy --config configs/policy/ppo_leaknet.yaml [--set key=value ...]
# Evaluate: python train.py evaluate --policy RUN --episodes 200 --seed 20000
# Why the lower rate: over training seeds 0-4 on sections 5000-5199, lr 3e-4 put two of five
# above the heuristic (IQM -9.49 against -9.06) and lr 1e-4 four of five (IQM -8.39; over
# seeds 0-9, seven of ten, IQM -8.25). With the matched filter it is the other way round
# (four of five at 3e-4, two at 1e-4), so ppo.yaml keeps 3e-4
# (benchmarks/results/final_v1/sweep_ppo_seeds*).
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
