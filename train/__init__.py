"""Training, evaluation and reports: the ``obsgym`` command and what it runs.

- :mod:`train.cli`: the ``obsgym`` command line (``list``, ``train``, ``evaluate``,
  ``report``, ``score``, ``sweep``, ``leaderboard``, ``bench``), one module per command
  in :mod:`train.commands`;
- :mod:`train.config`: env ids, algorithms and rl-zoo-style hyperparameter files;
- :mod:`train.sb3`: the Stable-Baselines3 path (training runs, callbacks, vec envs,
  wrappers);
- :mod:`train.evaluation`: one rollout code for every estimator, ``obsgym evaluate``
  and ``obsgym report``;
- :mod:`train.bench`: the envs' throughput on the user's machine (``obsgym bench``);
- :mod:`train.io`: small file helpers (strict JSON).
"""
