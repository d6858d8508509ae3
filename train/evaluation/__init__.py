"""Scoring and reports: one engine scores every estimator on an id's seeded episodes.

- :mod:`train.evaluation.engine`: the one scoring engine (estimators x seeded report
  episodes -> :class:`~train.evaluation.engine.Scores`);
- :mod:`train.evaluation.render`: its one renderer (Markdown, CSV, JSON, plots), escaper
  and number formatter;
- the views: :mod:`~train.evaluation.evaluate` (``obsgym evaluate``),
  :mod:`~train.evaluation.report` (``obsgym report``), :mod:`~train.evaluation.score`
  (``obsgym score``), :mod:`~train.evaluation.leaderboard` (``obsgym leaderboard``),
  with the results across seeds of :mod:`~train.evaluation.aggregate`.
"""
