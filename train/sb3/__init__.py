"""The Stable-Baselines3 path: training runs, the evaluation callback, vec envs, transforms.

- :mod:`train.sb3.train`: ``obsgym train`` for PPO, SAC, TD3 and RecurrentPPO, the
  :class:`~train.runs.lifecycle.Trainer` of the run lifecycle;
- :mod:`train.sb3.algorithms`: the algorithm classes and their constructor arguments
  (schedules, activations, action noise) from a hyperparameter entry;
- :mod:`train.sb3.checkpoint`: saving and loading models, ``VecNormalize`` statistics
  and replay buffers without pickle (tensors and arrays, rebuilt from ``config.yml``);
- :mod:`train.sb3.callbacks`: the evaluation callback (MSE in dB against ``mse_ref``);
- :mod:`train.sb3.vec_env`: the native vector envs behind SB3's ``VecEnv`` API;
- :mod:`train.sb3.rollout` and :mod:`train.sb3.policies`: SB3's ``evaluate_policy`` on
  seeded episodes, and the analytic baselines behind ``predict``;
- :mod:`train.sb3.transforms`: obsgym's observation, action and reward transforms,
  one implementation on ``N`` rows (arithmetic in :mod:`train.sb3.gating`), run on a
  vector env by :mod:`train.sb3.wrappers` and on one env by :mod:`train.sb3.gym_wrappers`;
"""
