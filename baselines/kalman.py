"""The Kalman designs and filters under one import path.

:mod:`baselines.kalman_designs` holds the designs (steady-state and periodic
gains), :mod:`baselines.kalman_filters` the runners; import from those or from
:mod:`baselines`.
"""

from baselines.kalman_designs import (
    KalmanDesign,
    PeriodicKalmanDesign,
    kalman_steady_state,
    periodic_kalman,
)
from baselines.kalman_filters import (
    KalmanFilter,
    KalmanFilterResult,
    PeriodicKalmanFilter,
    SteadyStateKalmanFilter,
    masked_update,
)

__all__ = [
    "KalmanDesign",
    "KalmanFilter",
    "KalmanFilterResult",
    "PeriodicKalmanDesign",
    "PeriodicKalmanFilter",
    "SteadyStateKalmanFilter",
    "kalman_steady_state",
    "masked_update",
    "periodic_kalman",
]
