"""MCV observer (median of candidate vectors, SICE JCMSI 2021)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import baselines.mcv as mcv_module
from baselines.errors import InfeasibleDesignError, NotDetectableError
from baselines.kalman_filters import SteadyStateKalmanFilter
from baselines.lmi import InaccurateSolutionWarning
from baselines.luenberger import GainObserver
from baselines.mcv import MCVDesign, MCVObserver, mcv_candidate_matrices, mcv_design
from baselines.metrics import episode_mse, peak_error
from baselines.protocol import Estimator

# The paper's plant.
A = np.array([[0.7, 0.5, -0.1], [0.0, 0.7, 0.1], [-0.3, 0.0, 0.9]])
BD = np.array([[0.1], [0.1], [0.2]])
BU = np.array([[-1.2], [-0.8], [1.4]])
C = np.array([[1.0, 2.0, -1.0], [0.0, -5.0, -0.2]])
D = np.array([[0.01], [0.02]])
E = np.array([[1.0, 1.0, 1.0]])
T_SIM = 2000


@pytest.fixture(scope="module")
def design3() -> MCVDesign:
    return mcv_design(A, C, BD, D, E, n_candidates=3)


@pytest.fixture(scope="module")
def design4() -> MCVDesign:
    return mcv_design(A, C, BD, D, E, n_candidates=4)


@pytest.fixture(scope="module")
def filter3() -> MCVDesign:
    return mcv_design(A, C, BD, D, E, n_candidates=3, form="filter")


def scenario(seed: int = 2021, outliers: bool = True, T: int = T_SIM):
    """Uniform w, v in [-1, 1]; outliers +-100 every 200 steps (y1), +-80 every 30 (y2)."""
    rng = np.random.default_rng(seed)
    us = np.sin(0.01 * np.arange(T))[:, None]
    xs, ys = np.empty((T, 3)), np.empty((T, 2))
    x = np.zeros(3)
    sign1 = sign2 = 1.0
    hit = np.zeros((T, 2), dtype=bool)
    for k in range(T):
        xs[k] = x
        ys[k] = C @ x + D[:, 0] * rng.uniform(-1.0, 1.0)
        if outliers and k > 0 and k % 200 == 0:
            ys[k, 0], sign1, hit[k, 0] = 100.0 * sign1, -sign1, True
        if outliers and k > 0 and k % 30 == 0:
            ys[k, 1], sign2, hit[k, 1] = 80.0 * sign2, -sign2, True
        x = A @ x + BU[:, 0] * us[k, 0] + BD[:, 0] * rng.uniform(-1.0, 1.0)
    return xs, ys, us, hit


def reference_mcv(Lg, ys, us, masks, selection, weights=None):
    """Brute-force MCV straight from the formulas; returns (x_hat[k|k-1], A^-1 m)."""
    F1 = Lg.shape[0]
    w = [1] * F1 if weights is None else list(weights)
    T = ys.shape[0]
    xh = [np.zeros(3)]
    filtered = []
    for k in range(T):
        cands = {}
        for i in range(F1):
            if k - i < 0 or not masks[k - i].all():
                continue
            c = (np.linalg.matrix_power(A, i + 1) - Lg[i] @ C) @ xh[k - i] + Lg[i] @ ys[k - i]
            for j in range(1, i + 1):
                c = c + np.linalg.matrix_power(A, j) @ BU @ us[k - j]
            cands[i] = c
        if k < F1:
            m = cands[0] if 0 in cands else A @ xh[k]
        elif not cands:
            m = A @ xh[k]
        elif selection == "median":
            pool = [cands[i] for i in sorted(cands) for _ in range(w[i])]
            m = np.array([sorted(v[d] for v in pool)[(len(pool) - 1) // 2] for d in range(3)])
        else:
            scored = []
            for i in sorted(cands):
                r = ys[k - i].sum() - (C @ xh[k - i - 1]).sum() + (C @ BU @ us[k - i - 1]).sum()
                scored += [(r, i)] * w[i]
            m = cands[sorted(scored)[(len(scored) - 1) // 2][1]]
        xh.append(m + BU @ us[k])
        filtered.append(np.linalg.solve(A, m))
    return np.array(xh[:-1]), np.array(filtered)


# ----------------------------------------------------------------------------- design


def check_invariance(design: MCVDesign) -> None:
    """Independent numpy check of every LMI at the returned design."""
    F1 = design.L.shape[0]
    powers, Bw, Dw, _ = mcv_candidate_matrices(A, BD, D, F1)
    P = design.P
    for i in range(F1):
        GH = np.hstack([powers[i] - design.L[i] @ C, Bw[i] - design.L[i] @ Dw[i]])
        bound = np.zeros((GH.shape[1],) * 2)
        bound[:3, :3] = (1 - design.alphas[i]) * P
        bound[3:, 3:] = design.alphas[i] * np.eye(GH.shape[1] - 3)
        assert np.linalg.eigvalsh(bound - GH.T @ P @ GH)[0] > 0
    assert (E @ np.linalg.solve(P, E.T)).item() <= design.gamma**2


def test_design_on_the_papers_plant(design3: MCVDesign) -> None:
    d = design3
    assert d.status == "optimal" and d.form == "predictor"
    assert d.L.shape == (3, 3, 2) and d.alphas.shape == (3,)
    assert np.all((d.alphas > 0) & (d.alphas < 1))
    np.testing.assert_allclose(d.scales, np.sqrt([2.0, 3.0, 4.0]))
    assert d.gamma_min <= d.gamma <= d.gamma_min * (1 + mcv_module.GAMMA_SLACK) * (1 + 1e-12)
    check_invariance(d)
    # The search costs ~100 LMI solves instead of the authors' 27,000.
    assert d.n_solves < 300
    # ... and beats the best point of a 10 x 10 x 10 grid over [0.05, 0.95]^3,
    # alpha = (0.65, 0.75, 0.95) with gamma = 1.2243 (measured offline: 1000 solves).
    grid_best = mcv_design(A, C, BD, D, E, 3, alphas=(0.65, 0.75, 0.95))
    assert grid_best.gamma_min == pytest.approx(1.2243, rel=1e-3)
    assert d.gamma_min < grid_best.gamma_min
    # Measured: gamma_min = 1.2040.
    assert d.gamma_min == pytest.approx(1.2040, rel=5e-3)


def test_design_four_candidates(design4: MCVDesign) -> None:
    assert design4.status == "optimal" and design4.L.shape == (4, 3, 2)
    check_invariance(design4)


def test_candidate_matrices() -> None:
    powers, Bw, Dw, s = mcv_candidate_matrices(A, BD, D, 3, scales=[1.0, 2.0, 3.0])
    np.testing.assert_allclose(powers[2], A @ A @ A)
    np.testing.assert_allclose(Bw[2], 3.0 * np.hstack([np.zeros((3, 1)), BD, A @ BD, A @ A @ BD]))
    np.testing.assert_allclose(Dw[1], 2.0 * np.hstack([D, np.zeros((2, 2))]))
    assert s.tolist() == [1.0, 2.0, 3.0]


def test_undetectable_candidate_pairs_raise() -> None:
    with pytest.raises(NotDetectableError, match=r"for MCV candidate 0 \(pair \(A\^1, C\)\)"):
        mcv_design(np.diag([1.5, 0.5]), [[0.0, 1.0]], [[0.1], [0.1]], [[0.1]], [[1.0, 1.0]])
    # (A, C) observable but (A^2, C) = (1.21 I, [1, 0]) is not detectable.
    A_rot = np.array([[0.0, 1.1], [1.1, 0.0]])
    with pytest.raises(NotDetectableError, match=r"for MCV candidate 1 \(pair \(A\^2, C\)\)"):
        mcv_design(A_rot, [[1.0, 0.0]], [[0.1], [0.1]], [[0.1]], [[1.0, 1.0]], n_candidates=2)


def test_infeasible_alphas_raise(monkeypatch: pytest.MonkeyPatch) -> None:
    # The unobservable (stable) mode 0.9 bounds the contraction of A - L C from below, so
    # (1 - alpha) P >= G^T P G needs alpha < 1 - 0.9^2 = 0.19.
    A2, C2 = np.diag([0.9, 0.5]), np.array([[0.0, 1.0]])
    args = (A2, C2, [[0.1], [0.1]], [[0.1]], [[1.0, 1.0]])
    assert mcv_design(*args, n_candidates=1, alphas=[0.15]).status == "optimal"
    # alpha = 0.5 is only weakly infeasible (feasible in the limit P_11 -> 0, gamma -> inf):
    # the solvers may end inaccurate (and warn), but no design is ever returned.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InaccurateSolutionWarning)
        with pytest.raises(InfeasibleDesignError, match=r"mcv_design.*must"):
            mcv_design(*args, n_candidates=1, alphas=[0.5])
    monkeypatch.setattr(mcv_module, "DIAGONAL_GRID", (0.5, 0.9))
    with pytest.raises(InfeasibleDesignError, match="must be feasible for some alpha") as info:
        mcv_design(*args, n_candidates=1)
    assert info.value.status in {"infeasible", "solver_error", "infeasible_inaccurate"}


def test_bad_alphas() -> None:
    with pytest.raises(ValueError, match=r"alphas must lie in the open interval \(0, 1\)"):
        mcv_design(A, C, BD, D, E, 2, alphas=[0.5, 1.0])


# ----------------------------------------------------------------------------- runner


@pytest.mark.parametrize("selection", ["median", "score"])
def test_runner_matches_brute_force(design3: MCVDesign, selection: str) -> None:
    _, ys, us, _ = scenario(T=300)
    rng = np.random.default_rng(11)
    masks = rng.random((300, 2)) > 0.08  # random dropouts: candidates drop out
    masks[150:156] = False  # six empty samples in a row: no candidate, open loop
    obs = MCVObserver(A, BU, C, design3, selection=selection, output="predicted")
    pred_ref, filt_ref = reference_mcv(design3.L, ys, us, masks, selection)
    np.testing.assert_allclose(obs.filter(ys, us, masks), pred_ref, atol=1e-10)
    filt = MCVObserver(A, BU, C, design3, selection=selection)
    np.testing.assert_allclose(filt.filter(ys, us, masks), filt_ref, atol=1e-10)
    stepped = [filt.step(ys[k], us[k], masks[k]) for k in range(300)]
    np.testing.assert_allclose(stepped, filt_ref, atol=1e-10)


@pytest.mark.parametrize("selection", ["median", "score"])
def test_weighted_selection_matches_brute_force(design4: MCVDesign, selection: str) -> None:
    _, ys, us, _ = scenario(T=250)
    masks = np.ones((250, 2), dtype=bool)
    obs = MCVObserver(
        A, BU, C, design4, selection=selection, weights=(4, 2, 2, 1), output="predicted"
    )
    pred_ref, _ = reference_mcv(design4.L, ys, us, masks, selection, weights=(4, 2, 2, 1))
    np.testing.assert_allclose(obs.filter(ys, us, masks), pred_ref, atol=1e-10)
    # The weights matter: unweighted selection differs.
    plain, _ = reference_mcv(design4.L, ys, us, masks, selection)
    assert not np.allclose(plain, pred_ref)


def test_startup_is_the_one_step_observer(design3: MCVDesign) -> None:
    _, ys, us, _ = scenario(T=10)
    mcv_out = MCVObserver(A, BU, C, design3).filter(ys, us)
    one_step = GainObserver.from_predictor(A, BU, C, design3.L[0]).filter(ys, us)
    np.testing.assert_allclose(mcv_out[:3], one_step[:3], atol=1e-12)


def test_filtered_output_is_consistent_with_the_prediction(design3: MCVDesign) -> None:
    _, ys, us, _ = scenario(T=200)
    filtered = MCVObserver(A, BU, C, design3, selection="score").filter(ys, us)
    predicted = MCVObserver(A, BU, C, design3, selection="score", output="predicted").filter(ys, us)
    # x_hat[k+1|k] = A x_hat[k|k] + B u[k]
    np.testing.assert_allclose(predicted[1:], filtered[:-1] @ A.T + us[:-1] @ BU.T, atol=1e-10)


@pytest.mark.parametrize("selection", ["median", "score"])
def test_outlier_rejection(design3: MCVDesign, selection: str) -> None:
    xs, ys, us, hit = scenario()
    assert hit.any(axis=1).sum() == 72  # outlier instants in 2000 steps
    mcv = MCVObserver(A, BU, C, design3, selection=selection)
    assert isinstance(mcv, Estimator) and mcv.form == "predictor"
    mse_mcv = episode_mse(xs, mcv.filter(ys, us))
    one_step = GainObserver.from_predictor(A, BU, C, design3.L[0])
    mse_l0 = episode_mse(xs, one_step.filter(ys, us))
    kf = SteadyStateKalmanFilter(A, BU, C, BD @ BD.T / 3, D @ D.T / 3 + 1e-6 * np.eye(2))
    mse_kf = episode_mse(xs, kf.filter(ys, us))
    # Measured (seed 2021): MCV 4.6e-3 (median) / 5.2e-3 (score); L_0 observer ~50, Kalman ~17.
    assert mse_mcv < 1e-3 * mse_l0
    assert mse_mcv < 1e-3 * mse_kf
    # Peak of |E e| of the MCV prediction stays below gamma over the whole run, outliers
    # included (measured 0.83 median, 0.87 score vs gamma = 1.205); the L_0 observer is ~100x off.
    pred = MCVObserver(A, BU, C, design3, selection=selection, output="predicted").filter(ys, us)
    assert peak_error(xs - pred, E) < design3.gamma
    pred_l0 = np.vstack([np.zeros((1, 3)), one_step.filter(ys, us)[:-1] @ A.T + us[:-1] @ BU.T])
    assert peak_error(xs - pred_l0, E) > 50 * design3.gamma


def test_peak_bound_without_outliers(design3: MCVDesign) -> None:
    # Theory: with clean data every candidate stays in the invariant ellipsoid.
    xs, ys, us, _ = scenario(seed=5, outliers=False)
    pred = MCVObserver(A, BU, C, design3, selection="score", output="predicted").filter(ys, us)
    e = xs - pred
    assert np.max(np.einsum("ki,ij,kj->k", e, design3.P, e)) <= 1.0
    assert np.max(np.abs(e @ E.T)) <= design3.gamma
    # Without outliers the median costs little against the plain one-step observer in
    # prediction (measured MSE 0.0097 vs 0.0068). The filtered output A^-1 m pays more
    # (0.0043 vs 1.0e-4): the one-step filter always uses y[k], the median often an older
    # sample.
    one_step = GainObserver.from_predictor(A, BU, C, design3.L[0]).filter(ys, us)
    one_step_pred = np.vstack([np.zeros((1, 3)), one_step[:-1] @ A.T + us[:-1] @ BU.T])
    pred_median = MCVObserver(A, BU, C, design3, output="predicted").filter(ys, us)
    assert np.mean((xs - pred_median) ** 2) < 2.0 * np.mean((xs - one_step_pred) ** 2)
    filt = MCVObserver(A, BU, C, design3).filter(ys, us)
    assert np.mean((xs - filt) ** 2) < 100.0 * np.mean((xs - one_step) ** 2)


def test_batch_filter_matches_single_runs(design3: MCVDesign) -> None:
    batch_ys = np.stack([scenario(seed=s, T=120)[1] for s in range(3)])
    batch_us = np.stack([scenario(seed=s, T=120)[2] for s in range(3)])
    obs = MCVObserver(A, BU, C, design3, selection="score")
    out = obs.filter(batch_ys, batch_us)
    for e in range(3):
        np.testing.assert_allclose(out[e], obs.filter(batch_ys[e], batch_us[e]), atol=1e-12)


def test_runner_errors(design3: MCVDesign) -> None:
    expected = r"selection must be one of 'median', 'score', 'gated'; got 'mean'"
    with pytest.raises(ValueError, match=expected):
        MCVObserver(A, BU, C, design3, selection="mean")
    with pytest.raises(ValueError, match=r"weights must be 3 integers >= 1"):
        MCVObserver(A, BU, C, design3, weights=(1, 2))
    with pytest.raises(ValueError, match=r"A must be invertible for output='filtered'"):
        MCVObserver(np.diag([1.0, 1.0, 0.0]), BU, C, design3)
    with pytest.raises(TypeError, match="design must be an MCVDesign"):
        MCVObserver(A, BU, C, design3.L)  # type: ignore[arg-type]
    singular = MCVObserver(np.diag([1.0, 1.0, 0.0]), BU, C, design3, output="predicted")
    assert singular.step([0.0, 0.0]).shape == (3,)


# ----------------------------------------------------------------------------- filter form


def reference_filter_mcv(K, P, ys, us, masks, selection, startup, gate=2.0):
    """Brute-force filter-form MCV from the formulas; returns (x_hat[k|k], x_hat[k|k-1])."""
    F1 = K.shape[0]
    T = ys.shape[0]
    xp = [np.zeros(3)]  # x_hat[k|k-1]
    xf = []
    for k in range(T):
        cands = {}
        for i in range(F1):
            if k - i < 0:
                if startup == "prior":
                    cands[i] = xp[k]
                continue
            if not masks[k - i].all():
                continue
            c = np.linalg.matrix_power(A, i) @ xp[k - i] + K[i] @ (ys[k - i] - C @ xp[k - i])
            for j in range(1, i + 1):
                c = c + np.linalg.matrix_power(A, j - 1) @ BU @ us[k - j]
            cands[i] = c
        if k < F1 and startup == "one_step":
            x = cands.get(0, xp[k])
        elif not cands:
            x = xp[k]
        elif selection == "score":
            scored = sorted(((ys[k - i] - C @ xp[k - i]).sum(), i) for i in cands)
            x = cands[scored[(len(scored) - 1) // 2][1]]
        else:
            pool = [cands[i] for i in sorted(cands)]
            med = np.array([sorted(v[d] for v in pool)[(len(pool) - 1) // 2] for d in range(3)])
            x = med
            if selection == "gated":
                for i in sorted(cands):
                    own = k - i >= 0  # a real candidate, not the prior stand-in
                    diff = cands[i] - med
                    if (own or startup == "prior") and np.sqrt(diff @ P @ diff) <= gate:
                        x = cands[i]
                        break
        xf.append(x)
        xp.append(A @ x + BU @ us[k])
    return np.array(xf), np.array(xp[:-1])


def check_filter_invariance(design: MCVDesign) -> None:
    """The filter-form LMIs re-derived from the error recursion (not from the module).

    e_i[k] = x[k] - x_i[k] = (A^(i+1) - K_i C A) e[k-i-1] + (A^i - K_i C) Bd w[k-i-1]
             - K_i D v[k-i] + sum_{j<i} A^j Bd w[k-1-j],
    with omega_i = [v[k-i]; w[k-1]; ...; w[k-i-1]] / s_i and s_i = sqrt(1 + (i + 1)).
    """
    P, K = design.P, design.K
    assert K is not None
    for i in range(K.shape[0]):
        Ai = np.linalg.matrix_power(A, i)
        s_i = np.sqrt(2.0 + i)
        G_i = A @ Ai - K[i] @ C @ A
        H_i = [-K[i] @ D]
        H_i += [np.linalg.matrix_power(A, j) @ BD for j in range(i)]
        H_i += [(Ai - K[i] @ C) @ BD]
        GH = np.hstack([G_i, s_i * np.hstack(H_i)])
        bound = np.zeros((GH.shape[1],) * 2)
        bound[:3, :3] = (1 - design.alphas[i]) * P
        bound[3:, 3:] = design.alphas[i] * np.eye(GH.shape[1] - 3)
        assert np.linalg.eigvalsh(bound - GH.T @ P @ GH)[0] > 0
    assert (E @ np.linalg.solve(P, E.T)).item() <= design.gamma**2
    np.testing.assert_allclose(design.L, np.einsum("ij,fjp->fip", A, K), atol=1e-14)


def test_filter_design_on_the_papers_plant(filter3: MCVDesign) -> None:
    d = filter3
    assert d.status == "optimal" and d.form == "filter" and d.K is not None
    assert d.K.shape == (3, 3, 2) and d.n_solves < 300
    check_filter_invariance(d)
    # Measured: gamma = 1.0597 for the bound on |E e[k|k]| (1.2052 for e[k+1|k]).
    assert d.gamma == pytest.approx(1.0597, rel=5e-3)


def test_filter_candidate_matrices() -> None:
    powers, Bw, Dw, _ = mcv_candidate_matrices(A, BD, D, 3, form="filter", C=C)
    np.testing.assert_allclose(powers[1], A @ A)
    np.testing.assert_allclose(Bw[1], np.sqrt(3.0) * np.hstack([np.zeros((3, 1)), BD, A @ BD]))
    np.testing.assert_allclose(Dw[2], 2.0 * np.hstack([D, np.zeros((2, 2)), C @ BD]), atol=1e-15)
    with pytest.raises(ValueError, match=r"C must be given for form='filter'"):
        mcv_candidate_matrices(A, BD, D, 3, form="filter")
    with pytest.raises(ValueError, match=r"form must be one of 'predictor', 'filter'; got 'x'"):
        mcv_candidate_matrices(A, BD, D, 3, form="x")


@pytest.mark.parametrize(
    ("selection", "startup"),
    [
        ("median", "one_step"),
        ("score", "one_step"),
        ("gated", "one_step"),
        ("gated", "prior"),
        ("median", "prior"),
    ],
)
def test_filter_runner_matches_brute_force(
    filter3: MCVDesign, selection: str, startup: str
) -> None:
    _, ys, us, _ = scenario(T=300)
    rng = np.random.default_rng(11)
    masks = rng.random((300, 2)) > 0.08
    masks[150:156] = False
    ref_f, ref_p = reference_filter_mcv(filter3.K, filter3.P, ys, us, masks, selection, startup)
    obs = MCVObserver(A, BU, C, filter3, selection=selection, startup=startup)
    assert obs.form == "filter"
    np.testing.assert_allclose(obs.filter(ys, us, masks), ref_f, atol=1e-10)
    stepped = [obs.step(ys[k], us[k], masks[k]) for k in range(300)]
    np.testing.assert_allclose(stepped, ref_f, atol=1e-10)
    pred = MCVObserver(A, BU, C, filter3, selection=selection, startup=startup, output="predicted")
    np.testing.assert_allclose(pred.filter(ys, us, masks), ref_p, atol=1e-10)


def test_filter_form_keeps_the_papers_ranking_in_x_hat_k_given_k(filter3: MCVDesign) -> None:
    # The paper's test (seed 2021, 72 outlier instants in 2000 steps), scored on
    # x_hat[k|k]. Measured MSE: median 4.4e-3, score 5.0e-3, gated 4.1e-4; the
    # one-step filter with K_0 23.3, the steady-state Kalman filter 17.4.
    xs, ys, us, _ = scenario()
    kf = SteadyStateKalmanFilter(A, BU, C, BD @ BD.T / 3, D @ D.T / 3 + 1e-6 * np.eye(2))
    mse_kf = episode_mse(xs, kf.filter(ys, us))
    mse_k0 = episode_mse(xs, GainObserver(A, BU, C, K=filter3.K[0]).filter(ys, us))
    for selection in ("median", "score", "gated"):
        x_hat = MCVObserver(A, BU, C, filter3, selection=selection).filter(ys, us)
        mse = episode_mse(xs, x_hat)
        assert mse < 1e-3 * mse_k0 and mse < 1e-3 * mse_kf, (selection, mse)
        # The design's peak bound on |E e[k|k]| holds through the outliers (measured
        # 0.65 median, 0.73 score, 0.52 gated vs gamma = 1.06).
        assert peak_error(xs - x_hat, E) < filter3.gamma
    gated = episode_mse(xs, MCVObserver(A, BU, C, filter3, selection="gated").filter(ys, us))
    median = episode_mse(xs, MCVObserver(A, BU, C, filter3).filter(ys, us))
    assert gated < 0.2 * median


def test_filter_form_costs_nothing_on_clean_data(design3: MCVDesign, filter3: MCVDesign) -> None:
    # Clean data (seed 5). The paper's predictor read out as A^-1 m costs 43x its own
    # one-step filter (measured 4.3e-3 vs 9.9e-5). The filter-form design keeps e[k|k] in
    # its ellipsoid whatever the selection, and the gated selection never rejects a
    # clean sample: it is exactly the one-step filter with K_0 (measured 2.35e-5).
    xs, ys, us, _ = scenario(seed=5, outliers=False)
    old = episode_mse(xs, MCVObserver(A, BU, C, design3).filter(ys, us))
    old_one_step = episode_mse(
        xs, GainObserver.from_predictor(A, BU, C, design3.L[0]).filter(ys, us)
    )
    assert old > 30 * old_one_step
    one_step = GainObserver(A, BU, C, K=filter3.K[0]).filter(ys, us)
    gated = MCVObserver(A, BU, C, filter3, selection="gated").filter(ys, us)
    np.testing.assert_allclose(gated, one_step, atol=1e-10)
    assert episode_mse(xs, gated) < old_one_step
    for selection in ("median", "score", "gated"):
        e = xs - MCVObserver(A, BU, C, filter3, selection=selection).filter(ys, us)
        assert np.max(np.einsum("ki,ij,kj->k", e, filter3.P, e)) <= 1.0


def test_filter_form_options_and_errors(filter3: MCVDesign) -> None:
    with pytest.raises(ValueError, match=r"startup='prior' needs selection='median' or 'gated'"):
        MCVObserver(A, BU, C, filter3, selection="score", startup="prior")
    with pytest.raises(ValueError, match=r"gate must be a finite real number > 0; got -1.0"):
        MCVObserver(A, BU, C, filter3, selection="gated", gate=-1.0)
    with pytest.raises(ValueError, match=r"startup must be one of 'one_step', 'prior'"):
        MCVObserver(A, BU, C, filter3, startup="warm")
    with pytest.raises(ValueError, match=r"search must be one of 'coordinate', 'diagonal'"):
        mcv_design(A, C, BD, D, E, 3, form="filter", search="grid")
    # A filter-form design needs no inverse of A for x_hat[k|k].
    singular = np.diag([0.5, 0.5, 0.0])
    design = mcv_design(singular, np.eye(3)[:2] + 0.1, BD, D, E, 2, form="filter")
    obs = MCVObserver(singular, BU, np.eye(3)[:2] + 0.1, design)
    assert obs.step([0.1, 0.2], [0.0]).shape == (3,)
    # The diagonal scan costs 9 alpha solves and lands above the full search's optimum.
    quick = mcv_design(A, C, BD, D, E, 3, form="filter", search="diagonal")
    assert quick.n_solves < 20 and quick.gamma >= filter3.gamma_min
