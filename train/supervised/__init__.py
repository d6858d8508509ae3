"""The supervised path: learned estimators trained by backpropagation on obsgym episodes.

It owns the torch data adapter over :mod:`obsgym.datasets` (:mod:`.data`), the estimators
KalmanNet and a GRU filter (:mod:`.models`; their hyperparameters are checked by
:mod:`train.runs.hyperparams`), training with validation and early stopping behind the run
lifecycle of :mod:`train.runs` (:mod:`.train`), weights saved and loaded without pickle and the
runner protocol of :mod:`baselines.protocol` around a trained model (:mod:`.runner`), and its
policy adapters (:mod:`.policy`: estimates on Estimate envs, KalmanNet's gain on Gain envs), so
the evaluation and report code (:mod:`.evaluate`) scores them like any baseline or agent.
"""
