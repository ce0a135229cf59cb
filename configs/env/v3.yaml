# Settings v3 (leakgym/PipeInspection-v3): what differs from v2 (configs/env/v2.yaml, over v1.yaml, over the v0
# defaults). The physics, the task and the batch invariance are v2's; only the way the
# kernel turns its counter hashes into normal numbers changes: the ziggurat method instead
# of Box-Muller, the same standard normal distribution at about half the cost
# (leakgym/physics/ziggurat.py). Every noise sample has other bits, a rounding change: since 0.2.0 an implementation option,
# not a new task version; v2 stays as it was.
noise:
  normal_generator: ziggurat
