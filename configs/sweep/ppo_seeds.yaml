# Five seeds of the default PPO config, each evaluated on 200 held-out sections.
# Run: python train.py sweep --config configs/sweep/ppo_seeds.yaml   (rerun the same command to resume)
# On a Ray cluster: add --address auto (or ray://host:port). Without Ray: a local process pool.
policy_config: configs/policy/ppo.yaml
seeds: [0, 1, 2, 3, 4]
overrides: []
evaluation:
  episodes: 200
  seed: 5000          # sections 5000..5199: disjoint from every training seed (>= 1,000,000)
backend:
  kind: auto          # auto: Ray if installed, else a local process pool
  workers: 2
  max_retries: 2
