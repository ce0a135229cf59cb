# Window dataset on v0 physics, as the default dataset was before v1.
# The configuration of the earlier figures (PaperInspection-v0: the paper physics and task), kept so
# that they can be rerun: python train.py dataset --config configs/dataset/v0.yaml --out data/v0
env_version: v0            # the v0 physics (leakgym/PaperInspection-v0)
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
splits:
  train: 160000
  val: 16000
  test: 16000
  # Out of distribution: drum spread 4x the training one, noise doubled, speeds never trained on.
  ood:
    traces: 16000
    noise_scale: 2.0
    sampling: {speed_range: [1.1, 1.3]}
    simulator: {scenario: {drum_variation: 0.12}}
  # Idealised: white sensor noise only, nominal drum, no FSR effects; leaks only (phi error
  # against the Cramer-Rao bound).
  ideal:
    traces: 8000
    sampling: {leak_fraction: 1.0}
    simulator:
      noise: {roughness: false, vibration: false, drift: false}
      sensor: {fsr_effects: false}
      scenario: {drum_variation: 0.0}
