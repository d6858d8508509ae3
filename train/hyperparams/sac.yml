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

# Not shipped on obsgym/LTIGain-v0: seed 0 of `default` ends at +14.7 dB after 1e5 steps
# (64 validation episodes; PPO's entry reaches +0.05 dB), about 12.5 minutes on one core;
# with the log reward of ppo.yml's default (RewardTransformWrapper kind: log) it is at
# +13.1 to +18.1 dB from 30k to 50k steps. td3.yml gives TD3's measurements there.
