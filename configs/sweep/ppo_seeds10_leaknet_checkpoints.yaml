# The ten seeds of ppo_seeds10_leaknet.yaml with a checkpoint every 100 000 decisions, so that
# `--select validation` chooses each seed's checkpoint among eight (the final model, the
# EvalCallback's best and six periodic ones) on validation sections 5000-5099.
# Train:  python train.py sweep --config configs/sweep/ppo_seeds10_leaknet_checkpoints.yaml   (rerun to resume)
# Rows:   python train.py benchmark --sweep runs/sweep/ppo_seeds10_leaknet_checkpoints --select validation --name ppo-residual-leaknet-dense
# Table:  python train.py benchmark --aggregate benchmarks/results/leaderboard
# Training is that of ppo_seeds10_leaknet.yaml (checkpointing draws no random numbers), so each
# seed's final model is the same.
policy_config: configs/policy/ppo_leaknet.yaml
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
overrides: [save_freq=100000]
evaluation:
  episodes: 200
  seed: 5000          # sections 5000..5199: disjoint from every training seed (>= 1,000,000)
backend:
  kind: local         # a process pool: no Ray start-up on one machine
  workers: 2
  max_retries: 2
