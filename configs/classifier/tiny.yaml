# Tiny LeakNet for the tests and smoke runs on data from configs/dataset/tiny.yaml (seconds).
seed: 0
threads: 1                 # tiny tensors run fastest on one thread
tensorboard: false
model:
  channels: [8, 8]
  kernel_sizes: [9, 5]
  strides: [4, 2]
  hidden: 16
  templates: 2
  template_taps: 9
training:
  epochs: 2
  batch_size: 64
  learning_rate: 0.003
  patience: 2
  positive_lag_range: [4, 40]
  out_of_band_fraction: 0.3
  threshold_false_alarm_rate: 0.01
