"""The drawn unknowns ``theta`` follow each prior's documented distribution.

One Kolmogorov-Smirnov test per coordinate, on 4000 episodes of the env's own
generation path (``Scenario.generate``) with a fixed seed, at significance level
ALPHA = 1e-3: a prior that draws from half its documented range gives a KS statistic
near 0.5 and a p-value below 1e-300, so such a bug fails every time, while the
correct law fails with probability 1e-3 per coordinate (never, for the fixed seed).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.stats

from obsgym import presets
from obsgym.uncertain import (
    NoiseScalePrior,
    RandomPlantPrior,
    SpringDamperPrior,
    UncertainScenario,
    WheelScalePrior,
)

ALPHA = 1e-3
N = 4000


def _theta(name: str, prior: object | None = None) -> tuple[UncertainScenario, np.ndarray]:
    sc = presets.scenario(name, horizon=2)
    if prior is not None:
        sc = dataclasses.replace(sc, prior=prior)
    assert isinstance(sc, UncertainScenario)
    return sc, sc.generate(np.random.default_rng(20240), n_episodes=N).theta


def _uniform(samples: np.ndarray, low: float, high: float, what: str) -> None:
    result = scipy.stats.kstest(samples, scipy.stats.uniform(loc=low, scale=high - low).cdf)
    assert result.pvalue > ALPHA, f"{what}: KS {result.statistic:.3f}, p = {result.pvalue:.2e}"


@pytest.mark.parametrize(
    ("name", "prior"),
    [
        ("mismatch", SpringDamperPrior()),
        ("mismatch", SpringDamperPrior(stiffness=(1.0, 3.0), damping=(0.2, 0.3))),
        ("gps_wheel_mismatch", WheelScalePrior()),
        ("noise_shift", NoiseScalePrior()),
        ("noise_shift", NoiseScalePrior(q_db=(-3.0, 5.0), r_db=(0.0, 20.0))),
    ],
)
def test_box_priors_draw_uniformly_on_their_box(name: str, prior: object) -> None:
    """Spring-damper (k, c), wheel scale s and the noise factors in dB: U[low, high] each."""
    sc, theta = _theta(name, prior)
    assert sc.prior is not None
    for j, ((low, high), what) in enumerate(zip(sc.prior.bounds(), sc.prior.theta_names)):
        assert theta.shape == (N, len(sc.prior.bounds()))
        _uniform(theta[:, j], low, high, what)


@pytest.mark.parametrize("basis", ["random", "observable"])
def test_random_plants_have_uniform_spectral_radii(basis: str) -> None:
    """``A = rho M / max|eig(M)|`` with ``rho ~ U[radius]`` (the same eigenvalues in both bases)."""
    prior = RandomPlantPrior(basis=basis)
    _, theta = _theta("random_plant_observable", prior)
    A, B, _ = prior.split(theta)
    rho = np.abs(np.linalg.eigvals(A)).max(axis=1)
    _uniform(rho, *prior.radius, f"spectral radius ({basis})")
    if basis == "random":
        # B is standard normal over sqrt(n), independent of the observability redraw.
        z = (B * np.sqrt(prior.n)).ravel()
        result = scipy.stats.kstest(z, scipy.stats.norm.cdf)
        assert result.pvalue > ALPHA, f"B: KS {result.statistic:.3f}, p = {result.pvalue:.2e}"
