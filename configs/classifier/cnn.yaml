# LeakNet from the forces alone, without the matched filter's inputs (model.mf_inputs, which the
# default has; python train.py classifier --config THIS --data data/default --out runs/cnn).
seed: 0
threads: 2                 # the project's benchmarks run on 2 cores
tensorboard: true          # used only if the tensorboard package is installed
model:
  channels: [24, 32, 48]
  kernel_sizes: [9, 5, 3]
  strides: [4, 2, 2]       # stride 4 first: a learned decimation of the 1 kHz samples
  hidden: 96
  templates: 8             # anchor speeds of the linear angle path's templates
  template_taps: 25        # template length, decimated samples (4 sensor samples each)
training:
  epochs: 30
  batch_size: 512
  learning_rate: 0.003
  warmup_fraction: 0.03
  weight_decay: 0.0001
  patience: 5
  positive_lag_range: [8, 72]
  out_of_band_fraction: 0.3          # leak calls outside the band, trained as "not here"
  threshold_false_alarm_rate: 0.001   # per window, on every call of the validation negatives
  time_limit_s: 1170                  # no epoch that would end past 19.5 min
  loss: {angle: 1.0, size: 0.2, lag: 1.0}
