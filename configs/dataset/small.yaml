# Small window dataset for the README quickstart (python train.py dataset --config THIS --out data/small).
# Each trace holds calls_per_trace successive detector windows (one per 20 ms control step), as the
# environment passes them; see leakgym/datasets/generate.py.
env_version: v4            # simulator settings of leakgym/PipeInspection-v4 (v0: PaperInspection-v0), then `simulator`
window_samples: 128        # W, samples at 1 kHz
calls_per_trace: 7         # C: a trace is W + (C - 1) * 20 = 248 samples
preroll_samples: 192       # dropped before each trace so drum and noise are in steady state
batch_size: 4096           # robots simulated together = chunk written at a time
simulator: {}              # environment sections (drum, contact, noise, sensor, robot, timing, scenario):
                           # leak diameter/pressure, joint/deposit ranges and drum spread come from scenario
sampling:
  leak_fraction: 0.5
  speed_range: [0.1, 1.1]  # |v|, m/s
  reverse_fraction: 0.25
  clean_weight: 0.2
  joint_weight: 0.3
  deposit_weight: 0.3
  speed_change_weight: 0.2
  # Speed profiles of every trace (any kind): a speed policy jitters, accelerates at the drive's
  # limit, stops and reverses (leakgym/datasets/profiles.py); weights of the families.
  profiles: {constant: 0.4, jitter: 0.3, accelerate: 0.1, stop: 0.1, reversal: 0.1}
  leaks_at_joints: true    # scenario.leak_at_joint_fraction (v1: 30 %) of the leaks sit on a joint's bead
splits:
  train: 40000
  val: 6000
  # Constant speeds only, as the earlier datasets' test split (comparable figures); the policy
  # split below holds the policy-driven speeds.
  test:
    traces: 6000
    sampling: {profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}}
  # Out of distribution: drum spread 4x the training one, noise doubled, speeds never trained on.
  ood:
    traces: 4000
    noise_scale: 2.0
    sampling: {speed_range: [1.1, 1.3], profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}}
    simulator: {scenario: {drum_variation: 0.12}}
  # Idealised: white sensor noise only, nominal drum, no FSR effects; leaks only (phi error
  # against the Cramer-Rao bound). Nominal also means none of v1's per-section draws (friction,
  # seal time, FSR gains: the bound is computed for the nominal values) and no stick-slip noise.
  ideal:
    traces: 3000
    sampling: {leak_fraction: 1.0, leaks_at_joints: false,  # the bound models the leak alone
               profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}}
    simulator:
      noise: {roughness: false, vibration: false, drift: false, stick_slip: false}
      sensor: {fsr_effects: false}
      scenario: {drum_variation: 0.0, friction_coefficient_range: null, seal_time_variation: 0.0,
                 sensor_gain_variation: 0.0}
  # Policy-driven speeds only: jitter, accelerations, stops, reversals (no constant speeds).
  policy:
    traces: 4000
    sampling: {profiles: {constant: 0.0, jitter: 1.0, accelerate: 1.0, stop: 1.0, reversal: 1.0}}
