# Tiny dataset for the tests and smoke runs (seconds): short windows, few traces.
window_samples: 64
calls_per_trace: 4         # traces of 64 + 3 * 20 = 124 samples
preroll_samples: 56
batch_size: 128
simulator: {}
sampling:
  leak_fraction: 0.5
  speed_range: [0.3, 1.1]
  reverse_fraction: 0.25
splits:
  train: 400
  val: 160
  test: 160
  ood:
    traces: 80
    noise_scale: 2.0
    sampling: {speed_range: [1.1, 1.3]}
    simulator: {scenario: {drum_variation: 0.12}}
  ideal:
    traces: 40
    sampling: {leak_fraction: 1.0}
    simulator:
      noise: {roughness: false, vibration: false, drift: false}
      sensor: {fsr_effects: false}
      scenario: {drum_variation: 0.0}
