# An Optuna search (Ray Tune's OptunaSearch on Ray, Optuna itself without) over the default
# PPO config: each trial trains with seed 0 and is scored by its mean held-out return.
policy_config: configs/policy/ppo.yaml
seeds: [0]
search:
  trials: 8
  metric: return
  space:
    learning_rate: [loguniform, 1.0e-4, 1.0e-3]
    ent_coef: [loguniform, 1.0e-5, 1.0e-2]
    gae_lambda: [uniform, 0.9, 0.99]
    gamma: [uniform, 0.99, 0.998]
evaluation:
  episodes: 100
  seed: 6000
backend:
  kind: auto
  workers: 2
  max_retries: 1
