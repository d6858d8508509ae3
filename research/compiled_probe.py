"""What a compiled core would buy (run by hand, not a test; needs ``pip install numba``).

numba is not a dependency of obsgym. This script measures, for the decision on
the env's speed targets (what a compiled core would unblock),
in one run:

1. whether numba's ``np.random.Generator`` methods reproduce numpy's streams
   exactly (so compiled episode generation could keep every seed's data);
2. the cost per random number of numpy's ``Generator.standard_normal`` /
   ``.random`` and of the same calls compiled, on one batch of 256 episodes of
   the ``--id`` env (its ``Scenario.n_draws``; ``obsgym/LTIGain-v0`` by default);
3. the cost of a call of a compiled function that takes a ``Generator``;
4. one step of the native gain vector env on 256 rows (numpy, under the
   reference gains) against the arithmetic of ``GainCore.step`` compiled
   (update, error, reward, the affine map to the next prior / innovation /
   observation; no info dict), with the results checked equal, and CartPole's
   whole vector step as the yardstick.

Usage, from the repository root (``pip install -e .`` and ``pip install numba``)::

    python research/compiled_probe.py [--id obsgym/LTIGain-v0]
"""

from __future__ import annotations

import argparse
import timeit
from typing import Any

import gymnasium as gym
import numpy as np

import obsgym  # noqa: F401  (registers the ids)
from obsgym.envs._core import OBS_BOUND

try:
    import numba
except ImportError:  # pragma: no cover
    raise SystemExit(
        "this probe needs numba (not an obsgym dependency): pip install numba"
    ) from None


def _best(fn: Any, number: int, repeat: int = 5) -> float:
    """Best time per call (s) over ``repeat`` runs of ``number`` calls."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


@numba.njit(cache=False)
def _draw_compiled(rng: Any, z: Any, u: Any) -> None:
    for i in range(z.shape[0]):
        z[i] = rng.standard_normal(z.shape[1])
        u[i] = rng.random(u.shape[1])


@numba.njit(cache=False)
def _gain_step_compiled(
    actions: Any,
    gain_unit: Any,
    x_prior: Any,
    innov: Any,
    info_f: Any,
    o_mse: int,
    c: Any,
    flat: Any,
    L: Any,
    x_post: Any,
    rewards: Any,
    obs: Any,
) -> None:
    """The no-divergence, history-1 path of ``GainCore.step``, row by row.

    ``info_f`` and ``c`` are the core's tables flattened to (N * T, .); ``flat``
    holds each row's ``row * T + k``.
    """
    N, n = x_prior.shape
    p = innov.shape[1]
    R = L.shape[0]
    for i in range(N):
        f = flat[i]
        e2 = 0.0
        for a in range(n):
            acc = x_prior[i, a]
            for b in range(p):
                g = min(max(actions[i, a * p + b], -1.0), 1.0)
                acc += gain_unit[a, b] * g * innov[i, b]
            x_post[i, a] = acc
            d = info_f[f, a] - acc
            e2 += d * d
        rewards[i] = -e2 / info_f[f, o_mse]
        for r in range(R):
            v = 0.0
            for a in range(n):
                v += L[r, a] * x_post[i, a]
            if n <= r < n + 2 * p:  # innovation rows: zero on unsampled channels
                v *= c[f + 1, n + 2 * p + (r - n) % p]
            v += c[f + 1, r]
            if r < n:
                x_prior[i, r] = v
            elif r < n + p:
                innov[i, r - n] = v
            else:
                obs[i, r - n - p] = min(max(v, -OBS_BOUND), OBS_BOUND)


def stream_check() -> bool:
    z, u = np.empty((3, 50)), np.empty((3, 20))
    _draw_compiled(np.random.default_rng(7), z, u)
    ref = np.random.default_rng(7)
    want = [(ref.standard_normal(50), ref.random(20)) for _ in range(3)]
    return all(np.array_equal(z[i], a) and np.array_equal(u[i], b) for i, (a, b) in enumerate(want))


def draw_costs(env_id: str, rows: int = 256) -> tuple[float, float, int]:
    """Seconds per number, numpy and compiled, for ``rows`` episodes drawn row by row."""
    env = gym.make(env_id)
    nz, nu = env.unwrapped.scenario.n_draws()
    z, u = np.empty((rows, nz)), np.empty((rows, nu))
    gens = [np.random.default_rng(i) for i in range(rows)]

    def numpy_rows() -> None:
        for i, g in enumerate(gens):
            g.standard_normal(out=z[i])
            g.random(out=u[i])

    compiled_gen = np.random.default_rng(0)
    _draw_compiled(compiled_gen, z, u)  # compile
    ours = _best(numpy_rows, 20)
    theirs = _best(lambda: _draw_compiled(compiled_gen, z, u), 20)
    total = rows * (nz + nu)
    return ours / total, theirs / total, nz + nu


def call_cost() -> float:
    """Seconds per call of a compiled function that takes a ``Generator`` (one row, no draws)."""
    gen = np.random.default_rng(0)
    z, u = np.empty((1, 0)), np.empty((1, 0))
    _draw_compiled(gen, z, u)
    return _best(lambda: _draw_compiled(gen, z, u), 2000)


def step_costs(env_id: str, rows: int = 256) -> tuple[float, float, float, bool]:
    """Seconds per 256-row step: numpy core, compiled kernel, CartPole's vector env; equal?

    The numpy step is timed over one episode under the reference gains (nothing
    diverges or resets), as ``benchmarks/step_costs.py`` does; the kernel on the
    same tables (its cost does not depend on the data).
    """
    venv = gym.make_vec(env_id, num_envs=rows, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    core = venv.unwrapped.core
    if core.history != 1 or core.residual or core.reference_in_obs or core.period != 1:
        raise SystemExit(f"--id must be a gain id with history 1 and M = 1; got {env_id}")
    T = core.horizon
    info_f = core._info_f.reshape(-1, core._info_f.shape[-1])
    c = core._c.reshape(-1, core._c.shape[-1])

    def actions() -> Any:
        return core.encode(core.refs.K[core.rows, core.k]).astype(np.float64)

    a0 = actions()
    args = (
        a0,
        core.gain_unit,
        core.x_prior.copy(),
        core.innov.copy(),
        info_f,
        core._col_mse_ref,
        c,
        core.rows * T + core.k,
        core._L,
        np.empty_like(core.x_prior),
        np.empty(rows),
        np.empty((rows, core.obs_dim)),
    )
    _gain_step_compiled(*args)
    x_prior, x_post, rewards, obs = args[2], args[9], args[10], args[11]
    want_rewards, _, _, info = core.step(a0)
    equal = bool(
        np.allclose(rewards, want_rewards, rtol=1e-12, atol=1e-12)
        and np.allclose(x_post, info["x_hat"], rtol=1e-12, atol=1e-12)
        and np.allclose(x_prior, core.x_prior, rtol=1e-12, atol=1e-12)
        and np.array_equal(obs.astype(np.float32), core.observe())
    )
    theirs = _best(lambda: _gain_step_compiled(*args), 2000)

    ours = float("inf")
    for seed in range(3):
        venv.reset(seed=seed)
        planned = []
        for _ in range(T - 1):
            planned.append(actions())
            core.k += 1  # plan the reference gains of the whole episode
        core.k[:] = 0
        start = timeit.default_timer()
        for a in planned:
            venv.step(a)
        ours = min(ours, (timeit.default_timer() - start) / len(planned))

    cart = gym.make_vec("CartPole-v1", num_envs=rows, vectorization_mode="vector_entry_point")
    cart.reset(seed=0)
    act = cart.action_space.sample()
    yardstick = _best(lambda: cart.step(act), 2000)
    return ours, theirs, yardstick, equal


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--id", default="obsgym/LTIGain-v0", help="a gain id (history 1, M = 1)")
    args = parser.parse_args(argv)
    print(f"numba {numba.__version__}, numpy {np.__version__}")
    print(f"compiled Generator draws reproduce numpy's stream: {stream_check()}")
    per_np, per_nb, count = draw_costs(args.id)
    print(
        f"draws of 256 episodes x {count} numbers ({args.id}), row by row: numpy "
        f"{per_np * 1e9:.2f} ns/number, compiled {per_nb * 1e9:.2f} ns/number "
        f"({per_np / per_nb:.1f}x)"
    )
    print(f"one call of a compiled function taking a Generator: {call_cost() * 1e6:.2f} us")
    ours, theirs, yardstick, equal = step_costs(args.id)
    print(
        f"gain env step, 256 rows: numpy (the native vector env) {ours * 1e6:.1f} us, compiled "
        f"kernel (no info dict) {theirs * 1e6:.1f} us, CartPole-v1 vector step "
        f"{yardstick * 1e6:.1f} us; results equal: {equal}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
