"""Exception classes shared by every obsgym package.

Each class refines a builtin so that callers can catch the builtin they expect
(``ValueError`` for bad input, ``RuntimeError`` for a failed design).
"""

from __future__ import annotations

__all__ = [
    "CovarianceUnavailableError",
    "DimensionError",
    "InfeasibleDesignError",
    "NotDetectableError",
    "NotObservableError",
    "ObsGymError",
    "UnknownNameError",
    "UnsupportedRenderModeError",
]


class ObsGymError(Exception):
    """Base class of every error raised on purpose by obsgym."""


class DimensionError(ObsGymError, ValueError):
    """An array has the wrong number of dimensions or the wrong shape."""


class NotObservableError(ObsGymError, ValueError):
    """The pair (A, C) is not observable (or not detectable, see subclass).

    Attributes
    ----------
    eigenvalues : tuple of complex
        The eigenvalues of A that fail the PBH test.
    """

    def __init__(self, message: str, eigenvalues: tuple[complex, ...] = ()) -> None:
        super().__init__(message)
        self.eigenvalues = tuple(eigenvalues)


class NotDetectableError(NotObservableError):
    """The pair (A, C) is not detectable: an unobservable mode has |lambda| >= 1."""


class InfeasibleDesignError(ObsGymError, RuntimeError):
    """A convex (LMI) design returned no usable solution.

    Attributes
    ----------
    status : str
        The solver status (cvxpy's ``problem.status``).
    gamma : float or None
        The performance level that was asked for, if any.
    """

    def __init__(self, message: str, status: str = "", gamma: float | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.gamma = gamma


class CovarianceUnavailableError(ObsGymError, TypeError):
    """An estimator asked for its error covariance has none to report.

    Raised by ``filter(..., return_cov=True)`` on a runner whose theory gives no
    covariance (it never reports a made-up matrix).
    """


class UnknownNameError(ObsGymError, ValueError):
    """A preset, env id or estimator name is not known; the message lists close matches."""


class UnsupportedRenderModeError(ObsGymError, ValueError, TypeError):
    """An env was asked for a ``render_mode`` it does not implement.

    A ``TypeError`` too: Stable-Baselines3's ``make_vec_env`` passes
    ``render_mode="rgb_array"`` by default and retries without it on a
    ``TypeError`` (the convention of an env without rendering).
    """
