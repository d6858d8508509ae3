"""Evaluation and reports: one rollout code for every estimator, on seeded episodes.

- :mod:`train.evaluation.rollout`: SB3's ``evaluate_policy`` on seeded episodes, the
  per-episode recorder and the dB summaries;
- :mod:`train.evaluation.policies`: analytic baselines behind SB3's ``predict``;
- :mod:`train.evaluation.evaluate`: ``obsgym evaluate`` (saved runs and baselines);
- :mod:`train.evaluation.report`: ``obsgym report`` (tables, plots, CSV and JSON).
"""
