# Five seeds of the default PPO config with the shipped LeakNet in the loop, each evaluated on
# 200 held-out sections (python train.py sweep --config THIS; rerun the same command to resume).
policy_config: configs/policy/ppo.yaml
seeds: [0, 1, 2, 3, 4]
overrides: [env_kwargs.detector=pretrained]
evaluation:
  episodes: 200
  seed: 5000          # sections 5000..5199: disjoint from every training seed (>= 1,000,000)
backend:
  kind: auto          # auto: Ray if installed, else a local process pool
  workers: 2
  max_retries: 2
