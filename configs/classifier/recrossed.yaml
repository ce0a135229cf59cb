# The default LeakNet trained for every pass over a leak, a reversal's re-pass included:
# the default config plus each other crossing of a leak the robot crosses again labelled as a leak
# at its own lags (training.label_every_crossing) and no out-of-band "not here" call from such
# traces (training.skip_recrossed_out_of_band), and no standstill guard (training.standstill_guard:
# false), so the threshold is fitted, and the detector scores, on every window as the training
# draws them: the calls of a leak crossed at a reversal mostly touch the standstill
# (python train.py classifier --config THIS --data data/default --out runs/recrossed).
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
  centring: true           # + a head c: is the leak centred in this window (lags training.centred_lag_range)
  centring_use: selection  # log sigma(c) picks the call whose estimates are read; the score stays log(1 + e^logit)
training:
  epochs: 30
  batch_size: 512
  learning_rate: 0.003
  warmup_fraction: 0.03
  weight_decay: 0.0001
  patience: 5
  positive_lag_range: [40, 88]        # inside the matched filter's wide lag search (32-95), so its inputs fit the call
  out_of_band_fraction: 0.3          # leak calls outside the band, trained as "not here"
  skip_recrossed_out_of_band: true   # ... but never from a trace that crosses its leak again
  label_every_crossing: true         # each other crossing of such a leak: a positive at its own lags
  standstill_guard: false            # windows touching a standstill are scored, as trained
  threshold_false_alarm_rate: 0.001   # per window, on every call of the validation negatives
  time_limit_s: 1170                  # no epoch that would end past 19.5 min
  angle_calibration: power           # tau kappa^beta on each validation leak's selected call (90 % intervals per size)
  centred_lag_range: [52, 76]        # the centring head's "centred" (25 lags, more than the 20-sample step)
  loss: {angle: 1.0, size: 0.2, lag: 1.0}
