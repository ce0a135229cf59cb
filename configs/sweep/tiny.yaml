# Two seeds of the tiny PPO config: the sweep's smoke test (seconds per trial).
policy_config: configs/policy/tiny.yaml
seeds: [0, 1]
overrides: []
evaluation:
  episodes: 4
  seed: 500
backend:
  kind: auto
  workers: 2
  max_retries: 1
