"""Native vector envs (``vector_entry_point``): one batched core, Gymnasium's autoreset rules,
and the same trajectories as ``gym.make`` single envs and ``gym.make_vec(..., "sync")``.

Every registered id runs a few short episodes (``horizon=HORIZON``) in both
autoreset modes. In the gain envs sub-env 1 applies the largest negative gains
from step 5, which makes its observer diverge within about 10 steps: it
terminates while the others go on, so the mixed reset path (some rows reset,
the others step) runs, and later every row truncates at once.

Floats are compared to ``RTOL``: the batched core sums in a different order than
the one-row path (matmul vs dot), which changes the last bits; integers, flags
and masks must be equal.

The baselines' batch ``filter`` (what the envs and reports run on many episodes
at once) must equal per-episode runs and the step-by-step protocol, for every
runner type that :func:`obsgym.reference.available_estimators` returns on the
one-rate, multirate and outlier scenarios.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from obsgym import DimensionError, scenarios
from obsgym.envs.vector import EstimateVectorEnv, GainVectorEnv
from obsgym.reference import available_estimators
from tests.conftest import ENV_IDS, GAIN_IDS

N = 3
HORIZON = 25
STEPS = 70  # about three episodes per sub-env
SEED = 40
DIVERGING = 1  # the gain sub-env driven unstable
MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
RTOL, ATOL = 1e-7, 1e-9
OBS_RTOL, OBS_ATOL = 1e-6, 1e-6


def _actions(env_id: str, act_dim: int) -> np.ndarray:
    """(STEPS, N, act_dim) float32: random in [-1.5, 1.5] (some out of the box), gains smaller."""
    rng = np.random.default_rng(7)
    if env_id in GAIN_IDS:
        a = rng.uniform(-0.2, 0.2, (STEPS, N, act_dim))
        a[5:, DIVERGING] = -1.0
    else:
        a = rng.uniform(-1.5, 1.5, (STEPS, N, act_dim))
    return a.astype(np.float32)


def _close(actual, expected, what: str, obs: bool = False) -> None:
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    if actual.dtype.kind in "biu" or expected.dtype.kind in "biu":
        np.testing.assert_array_equal(actual, expected, err_msg=what)
    else:
        rtol, atol = (OBS_RTOL, OBS_ATOL) if obs else (RTOL, ATOL)
        np.testing.assert_allclose(actual, expected, rtol=rtol, atol=atol, err_msg=what)


def _native(env_id: str, mode: AutoresetMode):
    return gym.make_vec(
        env_id,
        num_envs=N,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        horizon=HORIZON,
    )


class _SingleEnvs:
    """``N`` ``gym.make`` envs (sub-env ``i`` seeded ``SEED + i``) under Gymnasium's autoreset."""

    def __init__(self, env_id: str, mode: AutoresetMode) -> None:
        self.envs = [gym.make(env_id, horizon=HORIZON) for _ in range(N)]
        self.mode = mode
        self.ended = [False] * N

    def reset(self):
        return [env.reset(seed=SEED + i) for i, env in enumerate(self.envs)]

    def step(self, i: int, action):
        """(obs, reward, terminated, truncated, info, final) of sub-env ``i``.

        ``final`` is (last obs, last info) when SAME_STEP reset the sub-env, and
        ``info`` is then the step's info (what the native env reports).
        """
        env = self.envs[i]
        if self.mode == AutoresetMode.NEXT_STEP and self.ended[i]:
            self.ended[i] = False
            obs, info = env.reset()
            return obs, 0.0, False, False, info, None
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        if self.mode == AutoresetMode.NEXT_STEP:
            self.ended[i] = done
            return obs, reward, terminated, truncated, info, None
        if done:
            final = (obs, info)
            obs, _ = env.reset()
            return obs, reward, terminated, truncated, info, final
        return obs, reward, terminated, truncated, info, None


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_native_sub_env_i_is_the_single_env_seeded_seed_plus_i(env_id: str, mode) -> None:
    venv = _native(env_id, mode)
    singles = _SingleEnvs(env_id, mode)
    obs, info = venv.reset(seed=SEED)
    for i, (o, inf) in enumerate(singles.reset()):
        _close(obs[i], o, "reset obs", obs=True)
        for key, val in inf.items():
            _close(info[key][i], val, f"reset info[{key!r}]")
            assert info["_" + key][i]
    actions = _actions(env_id, venv.single_action_space.shape[0])
    ended_alone = 0
    for t in range(STEPS):
        obs, rewards, terminated, truncated, info = venv.step(actions[t])
        assert obs.dtype == np.float32 and venv.observation_space.contains(obs)
        assert rewards.dtype == np.float64 and np.all(np.isfinite(rewards))
        done = terminated | truncated
        ended_alone += int(done.any() and not done.all())
        for i in range(N):
            o, r, te, tr, inf, final = singles.step(i, actions[t, i])
            where = f"step {t}, sub-env {i}"
            _close(obs[i], o, f"{where}: obs", obs=True)
            assert rewards[i] == pytest.approx(r, rel=RTOL, abs=ATOL), where
            assert (terminated[i], truncated[i]) == (te, tr), where
            for key, val in inf.items():
                _close(info[key][i], val, f"{where}: info[{key!r}]")
                assert info["_" + key][i], f"{where}: _{key}"
            for key in set(info) - set(inf):  # step-only keys after a NEXT_STEP reset
                if not key.startswith(("_", "final")):
                    assert not info["_" + key][i], f"{where}: {key} must be masked out"
            if final is not None:
                assert info["_final_obs"][i] and info["_final_info"][i], where
                _close(info["final_obs"][i], final[0], f"{where}: final_obs", obs=True)
                for key, val in final[1].items():
                    _close(info["final_info"][key][i], val, f"{where}: final_info[{key!r}]")
                    assert info["final_info"]["_" + key][i]
            elif "_final_obs" in info:
                assert not info["_final_obs"][i], where
    if env_id in GAIN_IDS:
        assert ended_alone >= 1, "the diverging sub-env must end while the others go on"
    venv.close()


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_native_equals_make_vec_sync(env_id: str, mode) -> None:
    venv = _native(env_id, mode)
    sync = gym.make_vec(
        env_id,
        num_envs=N,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        horizon=HORIZON,
    )
    obs, info = venv.reset(seed=SEED)
    obs_s, info_s = sync.reset(seed=SEED)
    _close(obs, obs_s, "reset obs", obs=True)
    assert set(info) == set(info_s)
    for key in info_s:
        _close(info[key], info_s[key], f"reset info[{key!r}]")
    actions = _actions(env_id, venv.single_action_space.shape[0])
    for t in range(STEPS):
        obs, rewards, terminated, truncated, info = venv.step(actions[t])
        obs_s, rewards_s, terminated_s, truncated_s, info_s = sync.step(actions[t])
        _close(obs, obs_s, f"step {t}: obs", obs=True)
        _close(rewards, rewards_s, f"step {t}: rewards")
        _close(terminated, terminated_s, f"step {t}: terminated")
        _close(truncated, truncated_s, f"step {t}: truncated")
        done = terminated | truncated
        # SAME_STEP: the sync env reports the new episode's reset info for ended
        # rows, the native env the step just taken (also in final_info).
        rows = ~done if mode == AutoresetMode.SAME_STEP else np.ones(N, dtype=bool)
        for key, val in info_s.items():
            if key.startswith(("final", "_final")):
                continue
            if key.startswith("_"):
                _close(info[key][rows], val[rows], f"step {t}: info[{key!r}]")
            else:
                has = info_s["_" + key] & rows
                _close(info[key][has], val[has], f"step {t}: info[{key!r}]")
        if mode == AutoresetMode.SAME_STEP and done.any():
            _close(info["_final_obs"], info_s["_final_obs"], f"step {t}: _final_obs")
            for i in np.flatnonzero(done):
                _close(info["final_obs"][i], info_s["final_obs"][i], "final_obs", obs=True)
                for key, val in info_s["final_info"].items():
                    if not key.startswith("_"):
                        _close(info["final_info"][key][i], val[i], f"final_info[{key!r}]")
    venv.close()
    sync.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_native_env_is_one_batched_core_with_its_autoreset_mode(env_id: str) -> None:
    venv = gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point")
    native = venv.unwrapped
    assert isinstance(native, (EstimateVectorEnv, GainVectorEnv))
    assert native.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    venv.reset(seed=0)
    core = native.core
    assert core.num_envs == 4 and not hasattr(native, "envs")
    assert core.ep.x.shape[0] == 4 and core._info_f.shape[:2] == (4, core.horizon)
    assert venv.observation_space.shape == (4, core.obs_dim)
    assert venv.action_space.shape == (4, core.act_dim)
    same = _native(env_id, AutoresetMode.SAME_STEP)
    assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    with pytest.raises(ValueError, match="autoreset_mode must be"):
        gym.make_vec(
            env_id,
            num_envs=2,
            vectorization_mode="vector_entry_point",
            autoreset_mode=AutoresetMode.DISABLED,
        )


@pytest.mark.parametrize("env_id", ["obsgym/LTIEstimate-v0", "obsgym/MultirateGain-v0"])
def test_make_vec_in_all_three_modes(env_id: str) -> None:
    native = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    expected = [native.reset(seed=3)[0]]
    actions = np.zeros((4, *native.action_space.shape), dtype=np.float32)
    expected += [native.step(a)[0] for a in actions]
    for mode in ("sync", "async"):
        venv = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
        got = [venv.reset(seed=3)[0]] + [venv.step(a)[0] for a in actions]
        for t, (g, e) in enumerate(zip(got, expected)):
            _close(g, e, f"{mode} step {t}", obs=True)
        venv.close()
    native.close()


def test_float32_and_float64_actions_give_the_same_step() -> None:
    venvs = [_native("obsgym/LTIGain-v0", AutoresetMode.NEXT_STEP) for _ in range(2)]
    for venv in venvs:
        venv.reset(seed=1)
    a = np.random.default_rng(0).uniform(-1.2, 1.2, venvs[0].action_space.shape)
    out32 = venvs[0].step(a.astype(np.float32))
    out64 = venvs[1].step(a.astype(np.float32).astype(np.float64))
    assert out32[0].tobytes() == out64[0].tobytes() and np.array_equal(out32[1], out64[1])
    np.testing.assert_array_equal(out32[4]["K"], out64[4]["K"])


def test_bad_vector_actions_raise() -> None:
    venv = _native("obsgym/LTIEstimate-v0", AutoresetMode.NEXT_STEP)
    venv.reset(seed=0)
    a = np.zeros(venv.action_space.shape, dtype=np.float32)
    a[1, 0] = np.inf
    with pytest.raises(ValueError, match="action must be finite"):
        venv.step(a)
    with pytest.raises(DimensionError, match=r"action must have shape \(3, 2\)"):
        venv.step(np.zeros((2, 2), dtype=np.float32))
    assert np.all(venv.unwrapped.core.k == 0)  # nothing was consumed


# ------------------------------------------------------------------ batched baselines
BASELINE_SCENARIOS = ("lti", "multirate", "outlier")  # together: every runner type
DESIGN_LIMIT = 10.0  # seconds; a slower (LMI) design would be skipped, saying so
BATCH, SHORT = 4, 40


def _estimator_cases() -> list[tuple[str, str]]:
    return [
        (name, est)
        for name in BASELINE_SCENARIOS
        for est in available_estimators(scenarios.get(name))
    ]


@pytest.mark.parametrize("scenario_name, estimator", _estimator_cases())
def test_baseline_batch_filter_equals_single_episodes(scenario_name: str, estimator: str) -> None:
    sc = scenarios.get(scenario_name, horizon=SHORT)
    ep = sc.generate(np.random.default_rng(5), n_episodes=BATCH)
    start = time.perf_counter()
    runner = available_estimators(sc)[estimator].build()
    design = time.perf_counter() - start
    if design > DESIGN_LIMIT:
        pytest.skip(f"{estimator} took {design:.1f} s to design (> {DESIGN_LIMIT:g} s)")
    batch = runner.filter(ep.y, ep.u, ep.mask)
    assert batch.shape == (BATCH, SHORT, sc.plant.n)
    scale = float(np.abs(ep.x).max())
    # The Huber update iterates its weights until every episode of the batch has
    # converged (baselines.robust.WEIGHT_TOL): alone, an episode may stop earlier.
    atol = 1e-4 * scale if estimator == "robust_huber" else 1e-12 * scale
    for i in range(BATCH):
        single = runner.filter(ep.y[i], ep.u[i], ep.mask[i])
        np.testing.assert_allclose(batch[i], single, rtol=0, atol=atol, err_msg=f"episode {i}")
    runner.reset()
    steps = np.stack([runner.step(ep.y[-1, k], ep.u[-1, k], ep.mask[-1, k]) for k in range(SHORT)])
    np.testing.assert_allclose(steps, single, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("env_id", ["obsgym/OutlierEstimate-v0", "obsgym/MultirateGain-v0"])
def test_single_env_batches_of_episodes_are_the_vector_rows_episodes(env_id: str) -> None:
    """A single env draws RESET_BATCH episodes at a time; the episodes are unchanged.

    Row 0 of a native vector env seeded ``SEED`` draws one episode per reset from
    its generator; the single env seeded ``SEED`` draws them in batches. Over
    more than two batches every episode's states, measurements and masks agree,
    and ``reset(seed=...)`` in the middle of a batch starts the sequence again.
    """
    from obsgym.envs._core import RESET_BATCH

    horizon = 4
    episodes = 2 * RESET_BATCH + 3
    single = gym.make(env_id, horizon=horizon)
    venv = gym.make_vec(
        env_id,
        num_envs=2,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        horizon=horizon,
    )
    core = single.unwrapped.core
    vcore = venv.unwrapped.core
    zero = np.zeros((2, venv.single_action_space.shape[0]), dtype=np.float32)

    def vector_episode(first: bool) -> dict[str, np.ndarray]:
        if first:
            venv.reset(seed=SEED)
        ep = {name: getattr(vcore.ep, name)[0].copy() for name in ("x", "y", "mask", "start")}
        for _ in range(horizon):  # row 0 truncates and starts its next episode
            venv.step(zero)
        return ep

    expected = [vector_episode(i == 0) for i in range(episodes)]
    for i in range(episodes):
        single.reset(seed=SEED if i == 0 else None)
        for name, val in expected[i].items():
            _close(getattr(core.ep, name)[0], val, f"episode {i}: {name}")
    # A new seed mid-batch discards the rest: episode 0 again, then episode 1.
    for i in range(2):
        _, info = single.reset(seed=SEED if i == 0 else None)
        _close(info["state"], expected[i]["x"][0], f"after reseeding, episode {i}: state")
    single.close()
    venv.close()


def test_long_horizons_draw_fewer_episodes_at_once() -> None:
    """A batch never holds more than RESET_BATCH_STEPS steps; its episodes are unchanged."""
    from obsgym.envs._core import RESET_BATCH, RESET_BATCH_STEPS

    horizon = RESET_BATCH_STEPS // 3 + 1  # two episodes per batch
    env = gym.make("obsgym/LTIGain-v0", horizon=horizon)
    core = env.unwrapped.core
    states = []
    for i in range(3):  # crosses a batch boundary
        env.reset(seed=SEED if i == 0 else None)
        states.append(core.ep.x[0].copy())
    assert core._batch.num_envs == 2 < RESET_BATCH
    rng = np.random.default_rng(SEED)  # what Gymnasium's reset(seed=SEED) seeds
    expected = core.scenario.generate_each([rng] * 3, horizon=horizon).x
    for i in range(3):
        _close(states[i], expected[i], f"episode {i}: x")
    short = gym.make("obsgym/LTIGain-v0")
    short.reset(seed=SEED)
    assert short.unwrapped.core._batch.num_envs == RESET_BATCH
