"""The Stable-Baselines3 path: training runs, the evaluation callback, vec envs, transforms.

- :mod:`train.sb3.train`: ``obsgym train`` for PPO, SAC, TD3 and RecurrentPPO (the
  run lifecycle's :class:`~train.runs.lifecycle.Trainer`);
- :mod:`train.sb3.algorithms`: algorithm classes and constructor arguments of an entry;
- :mod:`train.sb3.checkpoint`: models, ``VecNormalize`` statistics and replay buffers
  saved and loaded without pickle;
- :mod:`train.sb3.callbacks` (and :mod:`train.sb3.zoo_callback` for rl-zoo3): the
  evaluation callback (MSE in dB against ``mse_ref``);
- :mod:`train.sb3.vec_env`: the native vector envs behind SB3's ``VecEnv`` API;
- :mod:`train.sb3.rollout` and :mod:`train.sb3.policies`: SB3's ``evaluate_policy`` on
  seeded episodes, and the analytic baselines behind ``predict``;
- :mod:`train.sb3.transforms`: observation, action and reward transforms on ``N`` rows
  (arithmetic in :mod:`train.sb3.gating`), run on a vector env by :mod:`train.sb3.wrappers`
  and on one env by :mod:`train.sb3.gym_wrappers`; :mod:`train.sb3.optuna_space`: PPO's
  search space.
"""
