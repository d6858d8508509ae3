# RecurrentPPO (sb3-contrib) hyperparameters per obsgym id, valid for rl-zoo3
# as they are (see ppo.yml for the keys).
# Recurrent policies carry their own memory: keep the env's history=1.
default:
  n_envs: 4
  n_timesteps: !!float 2e5
  policy: MlpLstmPolicy
  n_steps: 200
  batch_size: 200
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  policy_kwargs:
    log_std_init: -2.0
    lstm_hidden_size: 64
    net_arch: [64]

# The main job's id. Seed 0 of the default budget (2e5 steps) validated at +0.045 dB at 60k
# steps, -0.012 dB at 80k and +0.022 dB at 100k (64 episodes, 95 % intervals of about
# +-0.12 dB): the curve is flat from 60k steps on. 1e5 steps take about 15 minutes on one
# core (one torch thread; the LSTM's step-by-step validation rollouts take much of it).
obsgym/LTIGain-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: MlpLstmPolicy
  n_steps: 200
  batch_size: 200
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  policy_kwargs:
    log_std_init: -2.0
    lstm_hidden_size: 64
    net_arch: [64]
