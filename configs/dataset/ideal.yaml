# Idealised setting for phi against the Cramer-Rao bound (python train.py dataset --config THIS --out data/ideal):
# white sensor noise only (no roughness, vibration, drift, FSR effects or confounders), the nominal
# drum, constant known speeds. The white noise is raised from the default 0.01 N to 0.1 N so that the
# leaks' window SNRs (about 10-60 dB) straddle the range where the bound is a few degrees.
window_samples: 128
calls_per_trace: 7
preroll_samples: 192
batch_size: 4096
simulator:
  noise: {roughness: false, vibration: false, drift: false, sensor_noise_std: 0.1}
  sensor: {fsr_effects: false}
  scenario: {drum_variation: 0.0}
sampling:
  leak_fraction: 0.5
  speed_range: [0.1, 1.1]
  reverse_fraction: 0.25
  clean_weight: 1.0
  joint_weight: 0.0
  deposit_weight: 0.0
  speed_change_weight: 0.0
splits:
  train: 60000
  val: 6000
  test: 6000
