"""rls_kalman and joint_ekf converge to the clairvoyant filter on a long episode of one plant."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.joint_ekf import JointEKF
from baselines.rls import RLSKalmanFilter, companion_model
from obsgym import presets
from obsgym.reference import oracle_estimates, uncertain_estimators

#: Steps of the long episode and the scored tail (its second half).
LONG, TAIL = 5000, 2500
#: Largest dB gap to the clairvoyant filter over the tail (seeded plants below).
#: Measured on that plant: rls_kalman 0.10 dB, joint_ekf 0.06 dB.
TOLERANCE_DB = {"rls_kalman": 0.2, "joint_ekf": 0.15}


def _tail_gap(name: str, seed: int) -> float:
    sc = presets.scenario("random_plant_observable")
    ep = sc.generate(np.random.default_rng(seed), n_episodes=1, horizon=LONG)
    x_hat = uncertain_estimators(sc)[name].build().filter(ep.y, ep.u, ep.mask)
    x_ref = oracle_estimates(sc, ep)
    err = ((ep.x - x_hat) ** 2)[:, -TAIL:].sum()
    ref = ((ep.x - x_ref) ** 2)[:, -TAIL:].sum()
    return float(10 * np.log10(err / ref))


@pytest.mark.parametrize("name", ["rls_kalman", "joint_ekf"])
def test_converges_to_the_clairvoyant_filter_on_a_long_episode(name: str) -> None:
    """Fixed plant (seed 7), 5000 steps: the last 2500 within the stated dB of the oracle."""
    gap = _tail_gap(name, 7)
    assert gap < TOLERANCE_DB[name]


def test_without_forgetting_rls_kalman_gets_closer() -> None:
    """Forgetting 1 (an infinite memory) on the same plant: within 0.05 dB."""
    sc = presets.scenario("random_plant_observable")
    ep = sc.generate(np.random.default_rng(7), n_episodes=1, horizon=LONG)
    f = uncertain_estimators(sc)["rls_kalman"].build(forgetting=1.0)
    err = ((ep.x - f.filter(ep.y, ep.u, ep.mask)) ** 2)[:, -TAIL:].sum()
    ref = ((ep.x - oracle_estimates(sc, ep)) ** 2)[:, -TAIL:].sum()
    assert 10 * np.log10(err / ref) < 0.05


def test_companion_model_gives_the_markov_parameters() -> None:
    """``B`` of the observability form is ``[C B; C A B; C A^2 B]`` of any realisation."""
    rng = np.random.default_rng(0)
    A = 0.5 * rng.standard_normal((3, 3))
    B = rng.standard_normal((3, 1))
    C = rng.standard_normal((1, 3))
    poly = np.poly(A)  # 1, a_2, a_1, a_0
    b = np.array([(C @ np.linalg.matrix_power(A, k) @ B)[0, 0] for k in range(3)])
    # b_k = h_k + sum_(j<k) alpha_j h_(k-j)  (A(q) H(q) = B(q))
    bb = np.array([b[0], b[1] + poly[1] * b[0], b[2] + poly[1] * b[1] + poly[2] * b[0]])
    A_o, B_o = companion_model(poly[None, 1:], bb[None, :, None])
    np.testing.assert_allclose(B_o[0, :, 0], b, rtol=1e-12)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(A_o[0])), np.sort_complex(np.linalg.eigvals(A)), rtol=1e-9
    )


def test_step_and_filter_agree() -> None:
    sc = presets.scenario("random_plant_observable")
    ep = sc.generate(np.random.default_rng(1), n_episodes=1, horizon=30)
    for name in ("rls_kalman", "joint_ekf"):
        f = uncertain_estimators(sc)[name].build()
        whole = f.filter(ep.y[0], ep.u[0], ep.mask[0])
        f.reset()
        steps = np.array([f.step(ep.y[0, k], ep.u[0, k]) for k in range(30)])
        np.testing.assert_allclose(steps, whole, rtol=1e-10, atol=1e-12)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="forgetting must lie in"):
        RLSKalmanFilter(3, 1, np.eye(3), [[0.1]], forgetting=1.5)
    with pytest.raises(ValueError, match="param_noise must be"):
        JointEKF(2, 1, np.eye(2), [[0.1]], np.zeros(4), np.eye(4), param_noise=-1.0)
