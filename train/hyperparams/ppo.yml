# PPO (stable-baselines3) hyperparameters per obsgym id, rl-zoo style.
# Keys besides the PPO arguments: n_envs, n_timesteps, policy, env_kwargs, normalize,
# reward_transform, eval_freq (total env steps between evaluations), n_eval_episodes
# (see train/config.py). `default` is used for ids without their own entry.
default:
  n_envs: 4
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -2.0
    net_arch: [64, 64]

obsgym/LTIGain-v0:
  n_envs: 4
  n_timesteps: !!float 6e5
  policy: MlpPolicy
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -2.0
    net_arch: [64, 64]
