# The paper's task (leakgym/PaperInspection-v0) with every default written out: copy this file and edit what you need.
# Units are SI unless a key says otherwise (_mm, _bar, _s, _deg, _hz). Unknown keys are errors.
# tests/test_configs.py keeps this file equal to the code's defaults.
drum: paper            # Table I calibration (DrumParams.paper()); or a mapping of overrides
contact:
  friction_coefficient: 0.5
  band_length: 0.01
  smoothing_speed: 0.01
  approach_suction: true
  approach_gain: 0.1
  approach_length: 0.005
  seal_loss: true
  seal_speed_ref: 1.0
  seal_diameter_ref_mm: 2.0
  bump_impact_per_speed: 0.5
  friction_model: tanh          # tanh (v0) or dahl (presliding state: a stopped robot holds its force)
  presliding_length: 0.0005
  static_friction_ratio: 1.2
  seal_model: speed             # speed (v0) or dwell (dwell time vs a pressure-dependent time constant)
  seal_time_constant_s: 0.0025
  seal_pressure_ref_bar: 2.0
  seal_pressure_exponent: 1.0
  end_stop: false
  end_stop_tilt_deg: 6.0
  end_stop_stiffness: 20.0
  end_stop_damping: 0.02
  compression_only_springs: false
  membrane_detach: false
  detach_start_deg: 3.0
  detach_end_deg: 5.0
noise:
  sensor_white: true
  sensor_noise_std: 0.01
  roughness: true
  roughness_std_at_ref: 0.002
  roughness_ref_speed: 1.0
  roughness_exponent: 1.0
  roughness_correlation_time_s: 0.002
  vibration: true
  vibration_torque_per_speed: 0.001
  vibration_hz_per_speed: 30.0
  drift: true
  drift_std_per_sqrt_s: 0.005
  roughness_model: temporal     # temporal (v0) or spatial (correlation length in m)
  roughness_correlation_length: 0.005
  stick_slip: false
  stick_slip_torque_std: 0.0005
  stick_slip_speed: 0.05
sensor:
  fsr_effects: true
  preload: 2.0
  saturation: 20.0
  adc_lsb: 0.002
  hysteresis: false
  hysteresis_fraction: 0.1
  hysteresis_log_scale: 0.35
  hysteresis_force_floor: 0.1
  nonlinear: false
  fsr_half_force: 10.0
  fsr_exponent: 1.0
robot:
  max_speed: 1.3
  speed_time_constant_s: 0.15
  max_acceleration: 2.0
timing:
  substep_s: 0.001
  sample_rate_hz: 1000.0
  samples_per_control_step: 20
scenario:
  section_length: 24.0
  joints: true
  joint_spacing: 6.0
  joint_jitter: 0.2
  joint_force_range: [0.01, 0.05]
  joint_length_range: [0.004, 0.02]
  leak_count_range: [0, 3]
  leak_diameter_mm_range: [1.0, 8.0]
  pressure_bar_range: [1.0, 6.0]
  leak_near_joint_probability: 0.85
  leak_joint_spread: 0.3
  deposits: true
  deposit_count_range: [0, 3]
  deposit_force_range: [0.05, 0.5]
  deposit_length_range: [0.005, 0.05]
  min_feature_gap: 0.4
  start_margin: 1.0
  drum_variation: 0.03
  leak_at_joint_fraction: 0.0
  friction_coefficient_range: null
  seal_time_variation: 0.0
  sensor_gain_variation: 0.0
reward:
  time_cost_per_s: 0.25
  found_reward: 10.0
  phi_accuracy_reward: 5.0
  phi_accuracy_scale_deg: 20.0
  false_alarm_penalty: 4.0
  missed_penalty: 10.0
  miss_timing: episode_end
  miss_margin_m: 0.5
observation:
  window_samples: 100
  force_scale: 0.5
  force_clip: 20.0
  recent_peak_memory_s: 1.5
  mode: both
  history_bins: 0
  history_bin_m: 0.1
  pass_features: false
  pass_lookahead_m: 0.3
episode:
  max_time_s: 120.0
  match_tolerance: 0.15
  alarm_hold_max_s: 0.5
  decision_period_s: null
