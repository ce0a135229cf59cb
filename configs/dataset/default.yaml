# Window dataset for the learned leak detector (python train.py dataset --config THIS --out data/default).
# Each trace holds calls_per_trace successive detector windows (one per 20 ms control step), as the
# environment passes them; see leakgym/datasets/generate.py.
env_version: v4            # simulator settings of leakgym/PipeInspection-v4 (v0: PaperInspection-v0), then `simulator`
window_samples: 128        # W, samples at 1 kHz
calls_per_trace: 7         # C: a trace is W + (C - 1) * 20 = 248 samples
preroll_samples: 192       # dropped before each trace so drum and noise are in steady state
batch_size: 1024           # robots simulated together = chunk written at a time = one domain draw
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
  # Domain randomisation: each batch of 1024 traces scales every noise source by a factor drawn
  # log-uniform in [0.5, 2.2], and draws its drum spread (scenario.drum_variation, 3 % in v1)
  # log-uniform in [1.5 %, 15 %]: 313 draws of the pair (batches of 4096 and 160k traces gave
  # 39, and about one near the OOD corner). The OOD split combines the ends with speeds never
  # trained on.
  train: {traces: 320000, noise_scale_range: [0.5, 2.2], drum_variation_range: [0.015, 0.15]}
  # The detection threshold and the angle intervals' temperature are fitted on val, so its drum
  # is the environment's (3 %): with the wide training spread the intervals came out too wide
  # (90 % intervals covering 97.6 % of the 2-3 mm test leaks).
  val: {traces: 16000, noise_scale_range: [0.5, 2.2]}
  # Constant speeds only, as the earlier datasets' test split (comparable figures); the policy
  # split below holds the policy-driven speeds.
  test:
    traces: 16000
    sampling: {profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}}
  # Out of distribution: drum spread 4x the nominal, noise doubled (each inside the training
  # randomisation, but never together) and speeds never trained on (1.1-1.3 m/s). 64k traces:
  # with 16k the paired 95 % interval of the phi MAE difference was +-0.8 deg, wider than the
  # differences between models.
  ood:
    traces: 64000
    noise_scale: 2.0
    sampling: {speed_range: [1.1, 1.3], profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}}
    simulator: {scenario: {drum_variation: 0.12}}
  # Idealised: white sensor noise only, nominal drum, no FSR effects; leaks only (phi error
  # against the Cramer-Rao bound). Nominal also means none of v1's per-section draws (friction,
  # seal time, FSR gains: the bound is computed for the nominal values) and no stick-slip noise.
  ideal:
    traces: 8000
    sampling: {leak_fraction: 1.0, leaks_at_joints: false,  # the bound models the leak alone
               profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}}
    simulator:
      noise: {roughness: false, vibration: false, drift: false, stick_slip: false}
      sensor: {fsr_effects: false}
      scenario: {drum_variation: 0.0, friction_coefficient_range: null, seal_time_variation: 0.0,
                 sensor_gain_variation: 0.0}
  # Policy-driven speeds only: jitter, accelerations, stops, reversals (no constant speeds).
  policy:
    traces: 16000
    sampling: {profiles: {constant: 0.0, jitter: 1.0, accelerate: 1.0, stop: 1.0, reversal: 1.0}}
