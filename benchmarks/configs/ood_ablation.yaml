# OOD ablation: the default dataset's sampling, with the OOD split's three shifts (speeds
# 1.1-1.3 m/s, noise 2x, drum spread 4x) one at a time and together, 8000 traces each:
#   python train.py dataset --config benchmarks/configs/ood_ablation.yaml --out data/ood_ablation
#   python train.py evaluate-detector --checkpoint leakgym/pretrained/leaknet.pt --data data/ood_ablation \
#       --out runs/ood_ablation --splits in_dist,ood_speed,ood_noise,ood_drum,ood --crb-traces 0 \
#       --km-distance 0 --baselines matched_filter --no-plots
# Run on v1 before 0.2.0; its figures were not kept as a result file.
env_version: v1
window_samples: 128
calls_per_trace: 7
preroll_samples: 192
batch_size: 4096
simulator: {}
sampling:
  leak_fraction: 0.5
  speed_range: [0.1, 1.1]
  reverse_fraction: 0.25
  clean_weight: 0.2
  joint_weight: 0.3
  deposit_weight: 0.3
  speed_change_weight: 0.2
  profiles: {constant: 0.4, jitter: 0.3, accelerate: 0.1, stop: 0.1, reversal: 0.1}
  leaks_at_joints: true
splits:
  in_dist:
    traces: 8000
    sampling:
      profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}
  ood_speed:
    traces: 8000
    sampling:
      speed_range: [1.1, 1.3]
      profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}
  ood_noise:
    traces: 8000
    noise_scale: 2.0
    sampling:
      profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}
  ood_drum:
    traces: 8000
    sampling:
      profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}
    simulator:
      scenario: {drum_variation: 0.12}
  ood:
    traces: 8000
    noise_scale: 2.0
    sampling:
      speed_range: [1.1, 1.3]
      profiles: {constant: 1.0, jitter: 0.0, accelerate: 0.0, stop: 0.0, reversal: 0.0}
    simulator:
      scenario: {drum_variation: 0.12}
