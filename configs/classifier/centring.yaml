# LeakNet with a centring head: the default plus a per-window angle temperature
# (model.angle_temperature) and a head that says whether the leak is centred in the window
# (model.centring, trained on lags 52-76 of the windows holding a leak), whose log-probability
# is added to the score, so that the strongest call, where the estimates are read, is the centred
# one while detection keeps the default's wide band (python train.py classifier --config THIS
# --data data/default --out runs/centring). Against the default model it estimates the angle
# better, out of distribution too, and scores the policy-speed split higher; but it loses test
# ROC-AUC, raises more false alarms per km, and moves the opt-in white-noise refit away from
# the bound (measured on v1 before 0.2.0). Not the default for those three: the default
# (default.yaml) has the same head with model.centring_use: selection, which keeps it out of
# the score.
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
  centring: true           # + log sigma(c), c: is the leak centred in this window
training:
  epochs: 30
  batch_size: 512
  learning_rate: 0.003
  warmup_fraction: 0.03
  weight_decay: 0.0001
  patience: 5
  positive_lag_range: [40, 88]        # inside the matched filter's wide lag search (32-95), so its inputs fit the call
  out_of_band_fraction: 0.3          # leak calls outside the band, trained as "not here"
  threshold_false_alarm_rate: 0.001   # per window, on every call of the validation negatives
  time_limit_s: 1170                  # no epoch that would end past 19.5 min
  angle_calibration: power           # tau kappa^beta on each validation leak's strongest call (90 % intervals per size)
  centred_lag_range: [52, 76]        # the centring head's "centred" (25 lags, more than the 20-sample step)
  loss: {angle: 1.0, size: 0.2, lag: 1.0}
