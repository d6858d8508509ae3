"""Analytic state estimators on plain arrays (no Gymnasium).

The bottom layer of obsgym: design functions that return frozen dataclasses and
runners that share one protocol (``reset``, ``step(y, u, mask) -> x_hat[k|k]``,
``filter(ys, us, masks)``).
"""
