# PipeInspection-v1: what differs from v0 (the defaults in configs/env/default.yaml).
# An env built with version="v1" (as gym.make("leakgym/PipeInspection-v1") does) starts from
# the v0 defaults, applies this file, then the user's config and keyword overrides.
# Every change here alters results, which is why it is a new version; v0 stays as it was.

# -- task sections (speed-policy issue 8): decisions, observation, reward timing ----------
episode:
  decision_period_s: 0.06    # one decision per 3 control steps (sweep: benchmarks/sweep_decision_period.py)
observation:
  mode: features             # scalar features only (the detector condenses the force windows)
  history_bins: 3            # score history over position: 7 bins of 0.1 m centred on the robot
  history_bin_m: 0.1
  pass_features: true        # entries into the spots 0.3 m behind and ahead (re-checked or not)
reward:
  miss_timing: passed        # charge a miss when the leak is passed, refund it if found later
  miss_margin_m: 0.5
