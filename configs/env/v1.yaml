# The inspection task (leakgym/PipeInspection-v4; first as PipeInspection-v1): what differs from
# the paper's task (leakgym/PaperInspection-v0, the defaults in configs/env/default.yaml).
# An env built with version="v1" starts from those defaults, applies this file, then the
# user's config and keyword overrides; v2-v4 add only implementation options on top.
# Every change here alters the task, which is why it is a new version.
# docs/physics.md ("The v1 physical envelope") gives each setting's equation and source.
contact:
  friction_model: dahl            # presliding friction: a robot stopped over a leak stays deflected
  seal_model: dwell               # seal efficiency from dwell time d/|v| vs tau_m(dp)
  end_stop: true                  # stiff one-sided stop at 6 deg of tilt
  compression_only_springs: true  # springs lift off past their 2 N preload
  membrane_detach: true           # the membrane leaves the wall between 3 and 5 deg of tilt
noise:
  roughness_model: spatial        # correlation length 5 mm of travel (time = length / |v|)
  roughness_exponent: 0.25        # amplitude depends weakly on speed
  stick_slip: true                # membrane stick-slip noise at low speed
sensor:
  hysteresis: true                # FSR hysteresis, 10 % loop
  nonlinear: true                 # FSR conductance through the voltage divider
scenario:
  leak_diameter_mm_range: [0.5, 3.0]     # log-uniform, centred on the paper's 1-2 mm target
  pressure_bar_range: [2.0, 6.0]         # water distribution mains (assumption, docs/physics.md)
  leak_at_joint_fraction: 0.3            # share of leaks sitting on a joint's bead
  friction_coefficient_range: [0.3, 0.8] # mu per section, uniform
  seal_time_variation: 0.3               # log-normal spread of the seal time constant
  sensor_gain_variation: 0.052           # with drum_variation's 3 %: 6 % FSR part-to-part spread

# -- task sections (for speed policies): decisions, observation, reward timing ----------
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
