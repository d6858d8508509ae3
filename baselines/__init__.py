"""Analytic state estimators on plain arrays (no Gymnasium).

The bottom layer of obsgym: design functions that return frozen dataclasses and
runners that share one protocol (``reset``, ``step(y, u, mask) -> x_hat[k|k]``,
``filter(ys, us, masks)``).
"""

from baselines.errors import (
    DimensionError,
    InfeasibleDesignError,
    NotDetectableError,
    NotObservableError,
    ObsGymError,
    UnknownNameError,
)
from baselines.kalman import (
    KalmanDesign,
    KalmanFilter,
    KalmanFilterResult,
    PeriodicKalmanDesign,
    PeriodicKalmanFilter,
    SteadyStateKalmanFilter,
    kalman_steady_state,
    periodic_kalman,
)
from baselines.luenberger import (
    GainObserver,
    LuenbergerObserver,
    luenberger_gain,
    predictor_to_filter_gain,
)
from baselines.metrics import (
    DbSummary,
    db_summary,
    episode_mse,
    l2_gain,
    mse_db,
    outlier_move_fraction,
    peak_error,
)
from baselines.observability import (
    is_detectable,
    is_observable,
    is_stabilizable,
    observability_matrix,
    require_detectable,
    require_observable,
    uncontrollable_eigenvalues,
    unobservable_eigenvalues,
)
from baselines.protocol import Estimator, as_episode_batch
from baselines.robust import RobustKalmanFilter

__all__ = [
    "DbSummary",
    "DimensionError",
    "Estimator",
    "GainObserver",
    "InfeasibleDesignError",
    "KalmanDesign",
    "KalmanFilter",
    "KalmanFilterResult",
    "LuenbergerObserver",
    "NotDetectableError",
    "NotObservableError",
    "ObsGymError",
    "PeriodicKalmanDesign",
    "PeriodicKalmanFilter",
    "RobustKalmanFilter",
    "SteadyStateKalmanFilter",
    "UnknownNameError",
    "as_episode_batch",
    "db_summary",
    "episode_mse",
    "is_detectable",
    "is_observable",
    "is_stabilizable",
    "kalman_steady_state",
    "l2_gain",
    "luenberger_gain",
    "mse_db",
    "observability_matrix",
    "outlier_move_fraction",
    "peak_error",
    "periodic_kalman",
    "predictor_to_filter_gain",
    "require_detectable",
    "require_observable",
    "uncontrollable_eigenvalues",
    "unobservable_eigenvalues",
]

# H-infinity, multirate-LMI and MCV exports are appended below by their modules' authors.
