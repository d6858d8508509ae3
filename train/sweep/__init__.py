"""Grids of ``obsgym train`` runs (and Optuna searches) on Ray Tune; the command is
:mod:`train.commands.sweeping`.

- :mod:`train.sweep.grid`: the sweep specification (from flags or a sweep YAML), its
  validation and its expansion into trials (env id x algorithm x overrides x seed);
- :mod:`train.sweep.records`: the sweep folder (``sweep.json``, ``trials.json``), which
  makes ``--resume`` possible and records every failure with its reason;
- :mod:`train.sweep.trial`: what one Ray worker runs: exactly the training run
  ``obsgym train`` runs with the trial's flags, into the same run folder;
- :mod:`train.sweep.search`: the Optuna search space of ``--search optuna``;
- :mod:`train.sweep.engine`: Ray (embedded local, or a cluster by address), the Tune
  run with its per-trial resources and retries, the live progress table;
- :mod:`train.sweep.reaper`: the watchdog that ends a killed driver's processes.

Ray is an optional dependency (``pip install 'obsgym[sweep]'``); only :mod:`train.sweep.engine` and
:mod:`train.sweep.trial` import it, and only when a sweep runs.
"""
