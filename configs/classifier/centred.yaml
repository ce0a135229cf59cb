# LeakNet tuned for the angle: the default plus a per-window angle temperature
# (model.angle_temperature) and a narrower band of well-placed lags (52-76 instead of 40-88), so
# that the strongest call is the one with the leak centred and its angle comes from there
# (python train.py classifier --config THIS --data data/default --out runs/centred).
# Not the default: against the default model it estimates the angle better, but it loses OOD
# ROC-AUC and raises more false alarms per km (measured on v1 before 0.2.0; compare both with
# python train.py evaluate-detector on the same data).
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
  mf_inputs: true          # + the GLRT matched filter's score, angle, force and lag per window (learned correction)
  speed_envelope: true     # speeds past the fastest training window read as it in the MLP (no extrapolation)
  angle_temperature: true  # e^t on the whole angle: confidence falls without turning towards the net's correction
training:
  epochs: 30
  batch_size: 512
  learning_rate: 0.003
  warmup_fraction: 0.03
  weight_decay: 0.0001
  patience: 5
  positive_lag_range: [52, 76]        # centred leaks only (25 lags, more than the 20-sample step): the score peaks there
  out_of_band_fraction: 0.3          # leak calls outside the band, trained as "not here"
  threshold_false_alarm_rate: 0.001   # per window, on every call of the validation negatives
  time_limit_s: 1170                  # no epoch that would end past 19.5 min
  angle_calibration: power           # tau kappa^beta on each validation leak's strongest call (90 % intervals per size)
  loss: {angle: 1.0, size: 0.2, lag: 1.0}
