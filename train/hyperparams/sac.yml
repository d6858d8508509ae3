# SAC (stable-baselines3) hyperparameters per obsgym id, valid for rl-zoo3
# as they are (see ppo.yml for the keys).
default:
  n_envs: 1
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.5
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  policy_kwargs:
    net_arch: [64, 64]
