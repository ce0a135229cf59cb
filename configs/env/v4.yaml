# Settings v4 (leakgym/PipeInspection-v4): what differs from v3 (configs/env/v3.yaml, over v2, v1 and the v0
# defaults). The physics, the noise, the task and the batch invariance are v3's; only the
# compiled kernel's layout changes: each RK4 substep runs for a block of robots at once in a
# vectorised loop (leakgym/physics/lanes.py), with reciprocal multiplications and angle
# addition where v3 divides and calls libm. Every trajectory differs from v3's in its last
# bits, a rounding change: since 0.2.0 an implementation option, not a new task version; v3 stays as it was.
timing:
  kernel_layout: robots_innermost
