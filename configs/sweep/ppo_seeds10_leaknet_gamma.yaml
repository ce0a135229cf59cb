# The ten seeds of ppo_seeds10_leaknet.yaml with a discount horizon as long as an episode:
# gamma 0.9995 per 0.06 s decision (1/(1-gamma) = 2000 decisions = 120 s, the longest episode)
# instead of ppo_leaknet.yaml's 0.994 (167 decisions, 10 s, a third of a section driven at the
# heuristic's pace). The return charges 0.25 per second until the section's end, so at 0.994 the
# objective hardly sees what slowing down costs: the time a slower pace adds lands beyond the
# horizon while the finds it may buy land inside it, and training may drift to slow speeds
# that lose return. A checkpoint every 100 000 decisions for `--select validation`.
# Train:  python train.py sweep --config configs/sweep/ppo_seeds10_leaknet_gamma.yaml   (rerun to resume)
# Rows:   python train.py benchmark --sweep runs/sweep/ppo_seeds10_leaknet_gamma --name ppo-residual-leaknet-gamma
#         python train.py benchmark --sweep runs/sweep/ppo_seeds10_leaknet_gamma --select validation --name ppo-residual-leaknet-gamma-selected
# Table:  python train.py benchmark --aggregate benchmarks/results/leaderboard
# Two workers share two cores (each trial's torch uses one thread); --workers 1 on a busy machine.
policy_config: configs/policy/ppo_leaknet.yaml
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
overrides: [gamma=0.9995, save_freq=100000]
evaluation:
  episodes: 200
  seed: 5000          # sections 5000..5199: disjoint from every training seed (>= 1,000,000)
backend:
  kind: local         # a process pool: no Ray start-up on one machine
  workers: 2
  max_retries: 2
