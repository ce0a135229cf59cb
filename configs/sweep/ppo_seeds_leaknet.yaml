# Five seeds of the LeakNet PPO config (configs/policy/ppo_leaknet.yaml: the shipped LeakNet in
# the loop, lr 1e-4), each evaluated on 200 held-out sections.
# Run: python train.py sweep --config configs/sweep/ppo_seeds_leaknet.yaml   (rerun to resume)
# The same seeds at ppo.yaml's lr 3e-4: add --set "overrides=[learning_rate=3.0e-4]".
policy_config: configs/policy/ppo_leaknet.yaml
seeds: [0, 1, 2, 3, 4]
overrides: []
evaluation:
  episodes: 200
  seed: 5000          # sections 5000..5199: disjoint from every training seed (>= 1,000,000)
backend:
  kind: auto          # auto: Ray if installed, else a local process pool
  workers: 2
  max_retries: 2
