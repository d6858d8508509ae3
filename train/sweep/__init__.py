"""``obsgym sweep``: grids of ``obsgym train`` runs (and Optuna searches) on Ray Tune.

This package owns the sweep command and nothing else of training:

- :mod:`train.sweep.grid`: the sweep specification (from flags or a sweep YAML),
  its validation and its expansion into trials (env id x algorithm x
  hyperparameter overrides x seed);
- :mod:`train.sweep.records`: the sweep folder (``sweep.json``, ``trials.json``),
  which makes ``--resume`` possible and records every failure with its reason;
- :mod:`train.sweep.trial`: what one Ray worker runs: exactly
  :func:`train.sb3.train.train_run` on the config :func:`train.runs.config.resolve_run_config`
  gives for the trial's flags, so a trial's run folder is the one ``obsgym train``
  writes with the same flags;
- :mod:`train.sweep.search`: the Optuna search space of ``--search optuna``;
- :mod:`train.sweep.engine`: Ray (embedded local, or a cluster by address), the
  Tune run with its per-trial resources and retries, the live progress table.

Ray is an optional dependency (``pip install 'obsgym[sweep]'``); only
:mod:`train.sweep.engine` and :mod:`train.sweep.trial` import it, and only when
a sweep runs.
"""
