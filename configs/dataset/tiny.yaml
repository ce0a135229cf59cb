# Tiny dataset for the tests and smoke runs (seconds): short windows, few traces.
env_version: v4            # simulator settings of leakgym/PipeInspection-v4 (v0: PaperInspection-v0), then `simulator`
window_samples: 64
calls_per_trace: 4         # traces of 64 + 3 * 20 = 124 samples
preroll_samples: 56
batch_size: 128
simulator: {}
sampling:
  leak_fraction: 0.5
  speed_range: [0.3, 1.1]
  reverse_fraction: 0.25
  # Speed profiles of every trace (any kind): a speed policy jitters, accelerates at the drive's
  # limit, stops and reverses (leakgym/datasets/profiles.py); weights of the families.
  profiles: {constant: 0.4, jitter: 0.3, accelerate: 0.1, stop: 0.1, reversal: 0.1}
  leaks_at_joints: true    # scenario.leak_at_joint_fraction (v1: 30 %) of the leaks sit on a joint's bead
splits:
  train: 400
  val: 160
  test: 160
  ood:
    traces: 80
    noise_scale: 2.0
    sampling: {speed_range: [1.1, 1.3], profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}}
    simulator: {scenario: {drum_variation: 0.12}}
  ideal:
    traces: 40
    sampling: {leak_fraction: 1.0, leaks_at_joints: false,  # the bound models the leak alone
               profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}}
    simulator:
      noise: {roughness: false, vibration: false, drift: false, stick_slip: false}
      sensor: {fsr_effects: false}
      scenario: {drum_variation: 0.0, friction_coefficient_range: null, seal_time_variation: 0.0,
                 sensor_gain_variation: 0.0}  # nominal: none of v1's per-section draws
  # Policy-driven speeds only: jitter, accelerations, stops, reversals (no constant speeds).
  policy:
    traces: 80
    sampling: {profiles: {constant: 0.0, jitter: 1.0, accelerate: 1.0, stop: 1.0, reversal: 1.0}}
