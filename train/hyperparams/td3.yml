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

# Not shipped on obsgym/LTIGain-v0: no entry learns there within 1e5 steps. Seed 0 of
# `default` stays at +16.6 to +16.7 dB from 70k to 100k steps (64 validation episodes;
# PPO's entry reaches +0.05 dB); with Gaussian action noise (noise_type: normal,
# noise_std: 0.1) at +16.7 dB; with the noise and the log reward of ppo.yml's default
# (RewardTransformWrapper kind: log) at +18.5 dB, diverging on some validation episodes
# before. SAC's default on the same id ends at +14.7 dB. About 8 minutes per 1e5 steps
# on one core.
