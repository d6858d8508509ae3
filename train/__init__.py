"""Training, evaluation and reports: the ``obsgym`` command and what it runs.

The layers, lowest first; a module imports only from its own layer or lower ones:

1. :mod:`train.errors`: the library's errors;
2. :mod:`train.config` (algorithms, seeds, env ids), :mod:`train.names` (the allowlist of
   importable names, fuzzy matching), :mod:`train.assignments` (``KEY=VALUE`` overrides),
   :mod:`train.entries` (rl-zoo-style hyperparameter entries), :mod:`train.io` (atomic
   writes, strict JSON) and :mod:`train.bench` (the envs' throughput);
3. :mod:`train.runs`: run folders, their configs, records, locks and checkpoints;
4. :mod:`train.sb3`: the Stable-Baselines3 path (training runs, callbacks, vec envs, wrappers);
5. :mod:`train.supervised`: KalmanNet and the GRU filter, trained by backpropagation;
6. :mod:`train.evaluation`: one rollout code for every estimator, reports, the leaderboard;
7. :mod:`train.sweep`: grids of training runs and Optuna searches on Ray Tune;
8. :mod:`train.commands`: one module per command of ``obsgym`` (``list``, ``train``,
   ``evaluate``, ``report``, ``score``, ``sweep``, ``leaderboard``, ``bench``);
9. :mod:`train.cli`: the ``obsgym`` command line, which only dispatches.
"""
