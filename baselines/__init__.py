"""Analytic state estimators on plain arrays (no Gymnasium).

The bottom layer of obsgym: design functions that return frozen dataclasses and
runners that share one protocol (``reset``, ``step(y, u, mask) -> x_hat[k|k]``,
``filter(ys, us, masks)``).
"""

from baselines.errors import (
    CovarianceUnavailableError,
    DimensionError,
    InfeasibleDesignError,
    NotDetectableError,
    NotObservableError,
    ObsGymError,
    UnknownNameError,
)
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
from baselines.protocol import Estimator, Runner, as_episode_batch
from baselines.robust import RobustKalmanFilter

__all__ = [
    "CovarianceUnavailableError",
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
    "Runner",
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
# They are resolved lazily (PEP 562), so that ``import baselines`` does not import cvxpy.
_LMI_EXPORTS = {
    "HinfDesign": "baselines.hinf",
    "HinfFilter": "baselines.hinf",
    "hinf_filter": "baselines.hinf",
    "hinf_norm": "baselines.hinf",
    "peak_frequency": "baselines.hinf",
    "InaccurateSolutionWarning": "baselines.lmi",
    "CyclicSystem": "baselines.multirate",
    "MultirateDesign": "baselines.multirate",
    "PeriodicKalmanLMIDesign": "baselines.multirate",
    "PeriodicObserver": "baselines.multirate",
    "cyclic_reformulation": "baselines.multirate",
    "multirate_observer": "baselines.multirate",
    "periodic_kalman_lmi": "baselines.multirate",
    "sensor_masks": "baselines.multirate",
    "MCVDesign": "baselines.mcv",
    "MCVObserver": "baselines.mcv",
    "mcv_design": "baselines.mcv",
}
__all__ += [  # the keys of _LMI_EXPORTS, written out for linters
    "CyclicSystem",
    "HinfDesign",
    "HinfFilter",
    "InaccurateSolutionWarning",
    "MCVDesign",
    "MCVObserver",
    "MultirateDesign",
    "PeriodicKalmanLMIDesign",
    "PeriodicObserver",
    "cyclic_reformulation",
    "hinf_filter",
    "hinf_norm",
    "mcv_design",
    "multirate_observer",
    "peak_frequency",
    "periodic_kalman_lmi",
    "sensor_masks",
]


def __getattr__(name: str) -> object:
    """Import the LMI-based exports on first use."""
    if name in _LMI_EXPORTS:
        import importlib

        value = getattr(importlib.import_module(_LMI_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'baselines' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LMI_EXPORTS))


from typing import TYPE_CHECKING  # noqa: E402

if TYPE_CHECKING:  # static view of the lazy exports for type checkers
    from baselines.hinf import HinfDesign, HinfFilter, hinf_filter, hinf_norm, peak_frequency
    from baselines.lmi import InaccurateSolutionWarning
    from baselines.mcv import MCVDesign, MCVObserver, mcv_design
    from baselines.multirate import (
        CyclicSystem,
        MultirateDesign,
        PeriodicKalmanLMIDesign,
        PeriodicObserver,
        cyclic_reformulation,
        multirate_observer,
        periodic_kalman_lmi,
        sensor_masks,
    )
