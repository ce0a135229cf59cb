# Recurrent residual PPO with the shipped LeakNet in the loop: configs/policy/ppo_leaknet.yaml
# with sb3-contrib's RecurrentPPO, an LSTM under the actor's and the critic's MLPs.
# Train:    python train.py policy --config configs/policy/recurrent_ppo_leaknet.yaml [--set key=value ...]
# Evaluate: python train.py evaluate --policy RUN --episodes 200 --seed 20000
# Rows:     python train.py benchmark --policy RUN --name recurrent-ppo-residual-leaknet
# Why an LSTM: a leak's evidence arrives over several decisions, and the observation holds only
# a short score history; the LSTM state, reset at each episode start, keeps the episode so far.
# Needs sb3-contrib: pip install 'leakgym[recurrent]'.
leakgym/PipeInspection-v4:
  algo: recurrent_ppo
  n_envs: 32
  n_timesteps: 666667            # decisions: as ppo_leaknet.yaml
  policy: MlpLstmPolicy
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -2.0
    lstm_hidden_size: 64
    n_lstm_layers: 1
    enable_critic_lstm: true
  normalize:
    norm_obs: true
    norm_reward: true
  env_kwargs:
    detector: pretrained          # the shipped LeakNet (leakgym/pretrained/leaknet.pt)
  residual: true
  learning_rate: 1.0e-4
  n_steps: 256                  # each sub-env's rollout: the LSTM trains on sequences of it
  batch_size: 2048
  n_epochs: 5
  gamma: 0.994                  # 0.99 per 0.1 s: a discount horizon of about 10 s
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  eval_freq: 100000
  n_eval_episodes: 32
  save_freq: 200000
  seed: 0
  torch_threads: 1
