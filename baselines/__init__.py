"""Analytic state estimators on plain arrays (no Gymnasium).

The bottom layer of obsgym: design functions that return frozen dataclasses and
runners that share one protocol (``reset``, ``step(y, u, mask) -> x_hat[k|k]``,
``filter(ys, us, masks)``).

``import baselines`` loads the error classes only; every other name is imported
from its module on first use (PEP 562), so ``from baselines import KalmanFilter``
loads what the Kalman filter needs and only the LMI designs (``HinfFilter``,
``multirate_observer``, ``mcv_design``, ...) load cvxpy.
"""

from typing import TYPE_CHECKING

from baselines.errors import (
    CovarianceUnavailableError,
    DimensionError,
    InfeasibleDesignError,
    NotDetectableError,
    NotObservableError,
    ObsGymError,
    UnknownNameError,
)

#: The module of each public name, imported on first use.
_EXPORTS: dict[str, tuple[str, ...]] = {
    "baselines.kalman_designs": (
        "KalmanDesign",
        "PeriodicKalmanDesign",
        "kalman_steady_state",
        "periodic_kalman",
    ),
    "baselines.kalman_filters": (
        "KalmanFilter",
        "KalmanFilterResult",
        "PeriodicKalmanFilter",
        "SteadyStateKalmanFilter",
    ),
    "baselines.luenberger": (
        "GainObserver",
        "LuenbergerObserver",
        "luenberger_gain",
        "predictor_to_filter_gain",
    ),
    "baselines.consistency": (
        "ChiSquareScore",
        "CoverageScore",
        "NLLComparison",
        "NLLScore",
        "anees",
        "anis",
        "coverage",
        "gaussian_nll",
        "nees",
        "nis",
        "nll_db",
    ),
    "baselines.metrics": (
        "DbSummary",
        "db_summary",
        "episode_mse",
        "l2_gain",
        "mse_db",
        "outlier_move_fraction",
        "peak_error",
    ),
    "baselines.observability": (
        "is_detectable",
        "is_observable",
        "is_stabilizable",
        "observability_matrix",
        "require_detectable",
        "require_observable",
        "uncontrollable_eigenvalues",
        "unobservable_eigenvalues",
    ),
    "baselines.protocol": ("Estimator", "Runner", "as_episode_batch"),
    "baselines.robust": ("RobustKalmanFilter",),
    "baselines.hinf": ("HinfDesign", "HinfFilter", "hinf_filter", "hinf_norm", "peak_frequency"),
    "baselines.lmi": ("InaccurateSolutionWarning",),
    "baselines.multirate": (
        "CyclicSystem",
        "MultirateDesign",
        "PeriodicKalmanLMIDesign",
        "PeriodicObserver",
        "cyclic_reformulation",
        "multirate_observer",
        "periodic_kalman_lmi",
        "sensor_masks",
    ),
    "baselines.mcv": ("MCVDesign", "MCVObserver", "mcv_design"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = [
    "ChiSquareScore",
    "CovarianceUnavailableError",
    "CoverageScore",
    "CyclicSystem",
    "DbSummary",
    "DimensionError",
    "Estimator",
    "GainObserver",
    "HinfDesign",
    "HinfFilter",
    "InaccurateSolutionWarning",
    "InfeasibleDesignError",
    "KalmanDesign",
    "KalmanFilter",
    "KalmanFilterResult",
    "LuenbergerObserver",
    "MCVDesign",
    "MCVObserver",
    "MultirateDesign",
    "NLLComparison",
    "NLLScore",
    "NotDetectableError",
    "NotObservableError",
    "ObsGymError",
    "PeriodicKalmanDesign",
    "PeriodicKalmanFilter",
    "PeriodicKalmanLMIDesign",
    "PeriodicObserver",
    "RobustKalmanFilter",
    "Runner",
    "SteadyStateKalmanFilter",
    "UnknownNameError",
    "anees",
    "anis",
    "as_episode_batch",
    "coverage",
    "cyclic_reformulation",
    "db_summary",
    "episode_mse",
    "gaussian_nll",
    "hinf_filter",
    "hinf_norm",
    "is_detectable",
    "is_observable",
    "is_stabilizable",
    "kalman_steady_state",
    "l2_gain",
    "luenberger_gain",
    "mcv_design",
    "mse_db",
    "multirate_observer",
    "nees",
    "nis",
    "nll_db",
    "observability_matrix",
    "outlier_move_fraction",
    "peak_error",
    "peak_frequency",
    "periodic_kalman",
    "periodic_kalman_lmi",
    "predictor_to_filter_gain",
    "require_detectable",
    "require_observable",
    "sensor_masks",
    "uncontrollable_eigenvalues",
    "unobservable_eigenvalues",
]


def __getattr__(name: str) -> object:
    """Import a public name's module on first use."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'baselines' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_MODULE_OF))


if TYPE_CHECKING:  # the static view of the names resolved on first use
    from baselines.consistency import (
        ChiSquareScore,
        CoverageScore,
        NLLComparison,
        NLLScore,
        anees,
        anis,
        coverage,
        gaussian_nll,
        nees,
        nis,
        nll_db,
    )
    from baselines.hinf import HinfDesign, HinfFilter, hinf_filter, hinf_norm, peak_frequency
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
    from baselines.lmi import InaccurateSolutionWarning
    from baselines.luenberger import (
        GainObserver,
        LuenbergerObserver,
        luenberger_gain,
        predictor_to_filter_gain,
    )
    from baselines.mcv import MCVDesign, MCVObserver, mcv_design
    from baselines.metrics import (
        DbSummary,
        db_summary,
        episode_mse,
        l2_gain,
        mse_db,
        outlier_move_fraction,
        peak_error,
    )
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
