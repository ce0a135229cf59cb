# Ten seeds of the LeakNet PPO config (configs/policy/ppo_leaknet.yaml: the shipped LeakNet in
# the loop), each evaluated on 200 held-out sections; then one leaderboard row per seed.
# Train:  python train.py sweep --config configs/sweep/ppo_seeds10_leaknet.yaml   (rerun to resume)
# Rows:   python train.py benchmark --sweep runs/sweep/ppo_seeds10_leaknet --name ppo-residual-leaknet
# Table:  python train.py benchmark --aggregate benchmarks/results/leaderboard
# Two workers share two cores (each trial's torch uses one thread); --workers 1 on a busy machine.
policy_config: configs/policy/ppo_leaknet.yaml
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
overrides: []
evaluation:
  episodes: 200
  seed: 5000          # sections 5000..5199: disjoint from every training seed (>= 1,000,000)
backend:
  kind: local         # a process pool: no Ray start-up on one machine
  workers: 2
  max_retries: 2
