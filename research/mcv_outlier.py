"""Where the MCV observer stands on the ``outlier`` scenario, and why (run by hand).

Prints, on ``--episodes`` episodes of the registered ``outlier`` scenario drawn with
``numpy.random.default_rng(--seed)``, the MSE in dB against the env's ``mse_ref``
(the covariance-matched Kalman filter's analytic ``trace P[k|k]``, 0 dB) with a 95 %
interval over episodes, and the episode peak of ``|1^T e[k]|`` (the MCV paper's
signal ``E = [1, 1, 1]``), for:

- ``kalman``, ``robust_chi2`` and ``mcv`` of :func:`obsgym.reference.available_estimators`
  on the measurements with outliers;
- ``kalman`` and ``mcv`` on the clean measurements (their floor without outliers);
- two oracles that know which samples are outliers: the Kalman filter skipping each
  corrupted sample whole, and skipping only its corrupted channels. A selection among
  whole-sample candidates (MCV's) can do no better than the first; the channel-gated
  ``robust_chi2`` approaches the second.

Usage, from the repository root (``PYTHONPATH=.`` or the package installed)::

    python research/mcv_outlier.py [--episodes 300] [--seed 0]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from baselines.kalman_filters import KalmanFilter
from baselines.metrics import db_summary, peak_error
from obsgym import presets
from obsgym.reference import available_estimators


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    sc = presets.scenario("outlier")
    plant = sc.plant
    ep = sc.generate(np.random.default_rng(args.seed), args.episodes)
    kf = KalmanFilter(
        plant.A, plant.B, plant.C, plant.Q, plant.measurement_cov, G=plant.G,
        x0=plant.x0_mean, P0=plant.P0,
    )  # fmt: skip
    # mse_ref depends only on the (every-step) masks: the same for every episode.
    first = kf.filter(ep.y[:1], ep.u[:1], ep.mask[:1], return_covariances=True)
    mse_ref = float(np.mean(first.mse[0])) / plant.n
    specs = available_estimators(sc)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # solver accuracy notes of the LMI designs
        runners = {name: specs[name].build() for name in ("kalman", "robust_chi2", "mcv")}
    print(f"mcv: {specs['mcv'].description}")
    sample_ok = ep.mask & ~ep.outliers.any(axis=2, keepdims=True)
    channel_ok = ep.mask & ~ep.outliers
    rows = [
        ("kalman", runners["kalman"].filter(ep.y, ep.u, ep.mask)),
        ("robust_chi2", runners["robust_chi2"].filter(ep.y, ep.u, ep.mask)),
        ("mcv", runners["mcv"].filter(ep.y, ep.u, ep.mask)),
        ("kalman, clean y", runners["kalman"].filter(ep.y_clean, ep.u, ep.mask)),
        ("mcv, clean y", runners["mcv"].filter(ep.y_clean, ep.u, ep.mask)),
        ("oracle: kalman skipping corrupted samples", kf.filter(ep.y, ep.u, sample_ok)),
        ("oracle: kalman skipping corrupted channels", kf.filter(ep.y, ep.u, channel_ok)),
    ]  # fmt: skip
    E = np.ones((1, plant.n))
    print(f"{'estimator':44s} {'MSE dB [95% CI]':>26s}   peak |1^T e|: median, max")
    for name, x_hat in rows:
        mse = np.mean((ep.x - x_hat) ** 2, axis=(1, 2))
        d = db_summary(mse, np.full(mse.shape, mse_ref))
        peaks = [peak_error(ep.x[i] - x_hat[i], E) for i in range(len(x_hat))]
        print(
            f"{name:44s} {d.mean_db:+8.2f} [{d.ci_low_db:+7.2f}, {d.ci_high_db:+7.2f}]"
            f"   {np.median(peaks):8.3f} {np.max(peaks):8.3f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
