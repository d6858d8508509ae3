"""The Stable-Baselines3 path: training runs, the evaluation callback, vec envs, wrappers.

- :mod:`train.sb3.train`: ``obsgym train`` for PPO, SAC, TD3 and RecurrentPPO
  (run folders, hyperparameters, interrupts and ``--resume``);
- :mod:`train.sb3.checkpoint`: saving and loading models, ``VecNormalize`` statistics
  and replay buffers without pickle (tensors and arrays, rebuilt from ``config.yml``);
- :mod:`train.sb3.callbacks`: the evaluation callback (MSE in dB against ``mse_ref``);
- :mod:`train.sb3.vec_env`: the native vector envs behind SB3's ``VecEnv`` API;
- :mod:`train.sb3.wrappers`: obsgym's observation, action and reward transforms.
"""
