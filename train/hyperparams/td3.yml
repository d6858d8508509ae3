# TD3 (stable-baselines3) hyperparameters per obsgym id, valid for rl-zoo3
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

# The main job's id. With the default entry (no action noise: TD3 then explores only through
# its target-policy smoothing) seed 0 stays at +16.6 to +16.7 dB from 70k to 100k steps
# (64 validation episodes). Gaussian action noise of standard deviation 0.1 (rl-zoo3's
# usual setting for TD3) explores. About 8 minutes per 1e5 steps on one core.
obsgym/LTIGain-v0:
  n_envs: 1
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.5
  noise_type: normal
  noise_std: 0.1
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  policy_kwargs:
    net_arch: [64, 64]
