"""Memory checks before a core allocates its episode tables.

A request of ``num_envs`` episodes (``gym.make_vec(..., num_envs=10**9)``, a
trainer's ``n_envs``) fails before anything is allocated, with the memory it
needs, instead of a ``MemoryError`` from deep inside numpy.
"""

from __future__ import annotations

import os

from baselines.errors import ObsGymError
from obsgym.scenarios import Scenario

__all__ = ["MEMORY_CHECK_BYTES", "InsufficientMemoryError", "require_memory", "table_bytes"]


class InsufficientMemoryError(ObsGymError, MemoryError):
    """A request for more episode tables than the machine's available memory holds."""


#: Requests above this many bytes are checked against the available memory.
MEMORY_CHECK_BYTES = 2**28


def table_bytes(scenario: Scenario, num_envs: int, history: int = 1) -> int:
    """About how many bytes a core of ``num_envs`` rows holds for one episode per row.

    Per row and step, in float64: the episode (``x, u, y, y_clean, w, v``), its
    references (``x_hat_ref, mse_ref, K_ref``), the info table (the same again and
    the unknowns) and an observation-sized table (the estimate env's observations,
    the gain env's affine constants), plus the masks; twice that for the
    temporaries of building them.
    """
    plant = scenario.plant
    n, m, p, q, r = plant.n, plant.m, plant.p, plant.q, plant.r
    d = len(getattr(scenario, "theta_names", ()))
    episode = n + m + 2 * p + q + r
    refs = n + 1 + n * p
    info = 2 * n + 1 + q + r + n * p + d
    obs = history * (2 * p + n + m) + scenario.sensing.period + 2 * n + p
    per_step = 8 * (episode + refs + info + obs) + 4 * p
    return 2 * per_step * scenario.horizon * num_envs


def _available_bytes() -> int | None:
    """The memory available to a new allocation (``MemAvailable``), or None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def _size(count: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if count < 1000 or unit == "PB":
            return f"{count:.3g} {unit}"
        count /= 1000
    raise AssertionError("unreachable")


def require_memory(scenario: Scenario, num_envs: int, history: int = 1) -> None:
    """Fail before allocating when ``num_envs`` episodes cannot fit in the available memory.

    Raises
    ------
    InsufficientMemoryError
        With the memory the request needs (:func:`table_bytes`) and what is available,
        naming ``history`` when one episode alone does not fit, ``num_envs`` otherwise.
    """
    need = table_bytes(scenario, num_envs, history)
    if need < MEMORY_CHECK_BYTES:
        return
    available = _available_bytes()
    if available is None:
        return
    one = table_bytes(scenario, 1, history)
    if one > available:
        # One episode alone does not fit: the history (or the horizon) is the culprit.
        name, value = ("history", history) if history > 1 else ("horizon", scenario.horizon)
        raise InsufficientMemoryError(
            f"{name} must fit in memory: one episode of {scenario.horizon} steps with history "
            f"{history} needs about {_size(one)} for its tables, and {_size(available)} are "
            f"available; got {value}"
        )
    if need > available:
        raise InsufficientMemoryError(
            f"num_envs must fit in memory: {num_envs} envs of {scenario.horizon} steps need about "
            f"{_size(need)} for their episode tables, and {_size(available)} are available; "
            f"got {num_envs}"
        )
