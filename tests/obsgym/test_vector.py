"""Native vector envs (``vector_entry_point``): one batched core, Gymnasium's autoreset rules,
and the same trajectories as ``gym.make`` single envs and ``gym.make_vec(..., "sync")``.

Every registered id runs a few short episodes (``horizon=HORIZON``) in each
autoreset mode against ``SyncVectorEnv`` over ``gym.make`` (observations,
rewards, flags and every info key, mask and dtype, ``final_obs`` /
``final_info`` included; with ``DISABLED`` both reset the ended rows with
``reset_mask``). In the gain envs sub-env 1 applies the largest negative gains
from step 5, which makes its observer diverge within about 10 steps: it
terminates while the others go on, so the mixed reset path (some rows reset,
the others step) runs, and later every row truncates at once. Returned arrays
must be fresh and writable; ``np_random_seed``, ``max_episode_steps``,
``reset_mask`` validation, pickling and Gymnasium's own vector wrappers are
checked against what the sync env gives.

Floats are compared to ``RTOL``: the batched core sums in a different order than
the one-row path (matmul vs dot), which changes the last bits; integers, flags
and masks must be equal.

The baselines' batch ``filter`` (what the envs and reports run on many episodes
at once) must equal per-episode runs and the step-by-step protocol, for every
runner type that :func:`obsgym.reference.available_estimators` returns on the
one-rate, multirate and outlier scenarios.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from obsgym import DimensionError, presets
from obsgym.envs.vector import EstimateVectorEnv, GainVectorEnv
from obsgym.reference import available_estimators
from tests.conftest import ENV_IDS, ESTIMATE_IDS, GAIN_IDS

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


#: Every id as registered, then every Estimate id with covariance actions and NLL rewards.
CASES = [(env_id, {}) for env_id in ENV_IDS] + [
    (env_id, {"covariance": True, "reward": "nll"}) for env_id in ESTIMATE_IDS
]
CASE_IDS = [*ENV_IDS, *(f"{env_id}-covariance" for env_id in ESTIMATE_IDS)]


def _native(env_id: str, mode: AutoresetMode, **kwargs):
    return gym.make_vec(
        env_id,
        num_envs=N,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        horizon=HORIZON,
        **kwargs,
    )


class _SingleEnvs:
    """``N`` ``gym.make`` envs (sub-env ``i`` seeded ``SEED + i``) under Gymnasium's autoreset."""

    def __init__(self, env_id: str, mode: AutoresetMode, **kwargs) -> None:
        self.envs = [gym.make(env_id, horizon=HORIZON, **kwargs) for _ in range(N)]
        self.mode = mode
        self.ended = [False] * N

    def reset(self):
        return [env.reset(seed=SEED + i) for i, env in enumerate(self.envs)]

    def step(self, i: int, action):
        """(obs, reward, terminated, truncated, info, final) of sub-env ``i``.

        ``final`` is (last obs, last info) when SAME_STEP reset the sub-env, and
        ``info`` is then the new episode's reset info (Gymnasium's contract).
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
            obs, info = env.reset()
            return obs, reward, terminated, truncated, info, final
        return obs, reward, terminated, truncated, info, None


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@pytest.mark.parametrize(("env_id", "kwargs"), CASES, ids=CASE_IDS)
def test_native_sub_env_i_is_the_single_env_seeded_seed_plus_i(
    env_id: str, kwargs: dict, mode
) -> None:
    venv = _native(env_id, mode, **kwargs)
    singles = _SingleEnvs(env_id, mode, **kwargs)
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
            for key in set(info) - set(inf):  # step-only keys on a row that reset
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


def _same_info(actual: dict, expected: dict, where: str) -> None:
    """Batched infos equal key by key: the same keys and masks, dtypes, shapes and values.

    ``final_obs`` object arrays hold ``None`` on the same rows; nested infos
    (``final_info``) are compared the same way.
    """
    assert set(actual) == set(expected), f"{where}: keys differ: {set(actual) ^ set(expected)}"
    for key, exp in expected.items():
        act, what = actual[key], f"{where}[{key!r}]"
        if isinstance(exp, dict):
            assert isinstance(act, dict), what
            _same_info(act, exp, what)
            continue
        assert isinstance(act, np.ndarray) and act.dtype == exp.dtype, f"{what}: {act!r}"
        if exp.dtype == object:
            assert act.shape == exp.shape, what
            for i, (a, e) in enumerate(zip(act, exp)):
                assert (a is None) == (e is None), f"{what}[{i}]"
                if e is not None:
                    _close(a, e, f"{what}[{i}]", obs=True)
        else:
            _close(act, exp, what)


ALL_MODES = (*MODES, AutoresetMode.DISABLED)


@pytest.mark.parametrize("mode", ALL_MODES, ids=lambda m: m.value)
@pytest.mark.parametrize(("env_id", "kwargs"), CASES, ids=CASE_IDS)
def test_native_equals_make_vec_sync(env_id: str, kwargs: dict, mode) -> None:
    """Step by step against ``SyncVectorEnv`` over ``gym.make``: every array and info key.

    With ``DISABLED`` both reset the ended rows with ``reset_mask`` after each step.
    """
    venv = _native(env_id, mode, **kwargs)
    sync = gym.make_vec(
        env_id,
        num_envs=N,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        horizon=HORIZON,
        **kwargs,
    )
    obs, info = venv.reset(seed=SEED)
    obs_s, info_s = sync.reset(seed=SEED)
    _close(obs, obs_s, "reset obs", obs=True)
    _same_info(info, info_s, "reset info")
    actions = _actions(env_id, venv.single_action_space.shape[0])
    partial = mixed = 0
    for t in range(STEPS):
        obs, rewards, terminated, truncated, info = venv.step(actions[t])
        obs_s, rewards_s, terminated_s, truncated_s, info_s = sync.step(actions[t])
        where = f"step {t}"
        _close(obs, obs_s, f"{where}: obs", obs=True)
        _close(rewards, rewards_s, f"{where}: rewards")
        assert rewards.dtype == rewards_s.dtype, where
        _close(terminated, terminated_s, f"{where}: terminated")
        _close(truncated, truncated_s, f"{where}: truncated")
        _same_info(info, info_s, f"{where}: info")
        done = terminated | truncated
        mixed += int(done.any() and not done.all())
        if mode == AutoresetMode.DISABLED and done.any():
            obs, info = venv.reset(options={"reset_mask": done.copy()})
            obs_s, info_s = sync.reset(options={"reset_mask": done.copy()})
            _close(obs, obs_s, f"{where}: obs after reset_mask", obs=True)
            _same_info(info, info_s, f"{where}: info after reset_mask")
            partial += int(not done.all())
    if env_id in GAIN_IDS:
        assert mixed >= 1, "the diverging sub-env must end while the others go on"
        if mode == AutoresetMode.DISABLED:
            assert partial >= 1, "reset_mask must have reset some rows only"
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
    for mode in ALL_MODES:
        assert _native(env_id, mode).metadata["autoreset_mode"] == mode
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        gym.make_vec(
            env_id, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="sometimes"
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


def _arrays(out, where: str = "") -> list[tuple[str, np.ndarray]]:
    """Every numpy array in a reset or step return (infos and final_obs entries included)."""
    if isinstance(out, np.ndarray) and out.dtype == object:
        return [a for i, e in enumerate(out) if e is not None for a in _arrays(e, f"{where}[{i}]")]
    if isinstance(out, np.ndarray):
        return [(where, out)]
    if isinstance(out, dict):
        return [a for key, val in out.items() for a in _arrays(val, f"{where}[{key!r}]")]
    if isinstance(out, tuple):
        return [a for i, val in enumerate(out) for a in _arrays(val, f"{where}<{i}>")]
    return []


@pytest.mark.parametrize("mode", ALL_MODES, ids=lambda m: m.value)
@pytest.mark.parametrize("env_id", ["obsgym/MultirateEstimate-v0", "obsgym/GPSWheelGain-v0"])
def test_returned_arrays_are_fresh_writable_and_never_reused(env_id: str, mode) -> None:
    """What Gymnasium's vector envs guarantee: nothing returned is shared or read-only.

    Within a call no two arrays share memory (masks of different keys
    included); every array is writable; and overwriting everything a call
    returned changes nothing later: a twin env stepped alike, whose returns
    are left alone, gives the same results.
    """
    venv, twin = _native(env_id, mode), _native(env_id, mode)
    actions = _actions(env_id, venv.single_action_space.shape[0])

    def check(out, out_twin, where: str) -> None:
        arrays = _arrays(out)
        for name, a in arrays:
            assert a.flags.writeable, f"{where}{name} is read-only"
        for j, (name, a) in enumerate(arrays):
            for other, b in arrays[j + 1 :]:
                assert not np.shares_memory(a, b), f"{where}{name} shares memory with {other}"
        for (name, a), (_, b) in zip(arrays, _arrays(out_twin), strict=True):
            _close(a, b, f"{where}{name}", obs=a.dtype == np.float32)
            a[...] = True if a.dtype == bool else 7  # garbage the env must never see again

    check(venv.reset(seed=SEED), twin.reset(seed=SEED), "reset")
    for t in range(2 * HORIZON + 3):  # two episode ends, a divergence on the gain id
        out, out_twin = venv.step(actions[t]), twin.step(actions[t])
        done = out_twin[2] | out_twin[3]
        check(out, out_twin, f"step {t}")
        if mode == AutoresetMode.DISABLED and done.any():
            mask = done.copy()
            check(
                venv.reset(options={"reset_mask": mask}),
                twin.reset(options={"reset_mask": mask}),
                f"reset_mask after step {t}",
            )


def test_disabled_autoreset_refuses_to_step_an_ended_sub_env() -> None:
    venv = _native("obsgym/LTIEstimate-v0", AutoresetMode.DISABLED)
    venv.reset(seed=SEED)
    zero = np.zeros(venv.action_space.shape, dtype=np.float32)
    for _ in range(HORIZON):
        *_, truncated, _ = venv.step(zero)
    assert truncated.all()
    with pytest.raises(RuntimeError, match=r"sub-envs \[0, 1, 2\] have ended.*reset_mask"):
        venv.step(zero)
    venv.reset(options={"reset_mask": np.array([True, False, True])})
    with pytest.raises(RuntimeError, match=r"sub-envs \[1\] have ended"):
        venv.step(zero)
    _, info = venv.reset(options={"reset_mask": np.array([False, True, False])})
    assert info["_k"].tolist() == [False, True, False] and info["k"].tolist() == [0, 0, 0]
    _, _, _, truncated, info = venv.step(zero)
    assert info["k"].tolist() == [0, 0, 0] and not truncated.any()


@pytest.mark.parametrize(
    "mask, error, match",
    [
        ([True, False, True], TypeError, r"options\['reset_mask'\] must be a numpy array; got li"),
        (np.ones(2, dtype=bool), ValueError, r"must have shape \(3,\); got \(2,\)"),
        (np.ones(3, dtype=int), TypeError, r"must have dtype bool; got int64"),
        (np.zeros(3, dtype=bool), ValueError, r"at least one True value"),
    ],
)
def test_bad_reset_masks_raise(mask, error, match) -> None:
    venv = _native("obsgym/LTIGain-v0", AutoresetMode.DISABLED)
    venv.reset(seed=SEED)
    with pytest.raises(error, match=match):
        venv.reset(options={"reset_mask": mask})
    fresh = _native("obsgym/LTIGain-v0", AutoresetMode.DISABLED)
    partial = np.ones(N, dtype=bool)
    partial[0] = False
    with pytest.raises(ValueError, match="must be all True on the first reset"):
        fresh.reset(options={"reset_mask": partial})


@pytest.mark.parametrize("env_id", ["obsgym/LTIGain-v0", "obsgym/OutlierEstimate-v0"])
def test_np_random_seed_is_each_sub_envs_seed_as_in_sync(env_id: str) -> None:
    n = 4
    native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", horizon=5)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", horizon=5)
    first = native.unwrapped.np_random_seed  # before any seed: random, but real seeds
    assert len(first) == n and all(isinstance(s, int) and s >= 0 for s in first)
    obs, _ = native.reset()
    again = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", horizon=5)
    _close(again.reset(seed=list(first))[0], obs, "reseeded with np_random_seed", obs=True)
    for seed in ([5, 6, 7, 8], 3, [None, 11, None, 12], None):
        native.reset(seed=seed)
        sync.reset(seed=seed)
        assert native.unwrapped.np_random_seed == sync.unwrapped.np_random_seed, seed
        assert native.unwrapped.get_attr("np_random_seed") == sync.get_attr("np_random_seed")
    assert native.unwrapped.np_random_seed == (3, 11, 5, 12)
    rng = np.random.default_rng(0)
    native.unwrapped.set_attr("np_random", rng, rows=[2])
    assert native.unwrapped.np_random_seed == (3, 11, -1, 12)
    assert native.unwrapped.np_random[2] is rng


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"max_episode_steps": 5},
        {"num_envs": 3, "autoreset_mode": AutoresetMode.SAME_STEP, "horizon": 9},
        {"num_envs": 2, "autoreset_mode": AutoresetMode.DISABLED, "gain_scale": 3.0},
    ],
)
def test_make_vec_from_the_vector_envs_spec_rebuilds_it(kwargs) -> None:
    """Gymnasium's ``test_make_vec_with_spec`` on a native env (with and without a spec limit)."""
    import dataclasses

    spec = dataclasses.replace(gym.spec("obsgym/LTIGain-v0"), max_episode_steps=None)
    for sp in (spec, dataclasses.replace(spec, max_episode_steps=200)):
        venv = gym.make_vec(sp, vectorization_mode="vector_entry_point", **kwargs)
        again = gym.make_vec(venv.spec)
        assert again.spec == venv.spec and type(again) is type(venv)
        assert again.num_envs == venv.num_envs
        assert again.unwrapped.horizon == venv.unwrapped.horizon
        assert again.metadata["autoreset_mode"] == venv.metadata["autoreset_mode"]
        assert again.observation_space == venv.observation_space
        assert again.unwrapped.core.gain_scale == venv.unwrapped.core.gain_scale
        _close(again.reset(seed=1)[0], venv.reset(seed=1)[0], "reset obs", obs=True)


def _episode_lengths(venv, steps: int) -> list[int]:
    """Steps at which sub-env 0 truncated (all-zero actions, NEXT_STEP)."""
    venv.reset(seed=SEED)
    zero = np.zeros(venv.action_space.shape, dtype=np.float32)
    ends, start = [], 0
    for t in range(steps):
        _, _, terminated, truncated, _ = venv.step(zero)
        if truncated[0] or terminated[0]:
            ends.append(t + 1 - start)
            start = t + 2  # the next step is the reset
    return ends


@pytest.mark.parametrize("env_id", ["obsgym/LTIEstimate-v0", "obsgym/GPSWheelGain-v0"])
def test_max_episode_steps_caps_the_horizon_as_in_sync_mode(env_id: str) -> None:
    """``make_vec(..., max_episode_steps=N)`` works natively and ends episodes as sync does.

    Both with a spec that declares no limit and with one whose
    ``max_episode_steps`` is the horizon (what ``make_vec`` passes when the
    caller does not, as the registered specs declare it).
    """
    import dataclasses

    def native(spec, **kwargs):
        return gym.make_vec(spec, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)

    def sync(spec, **kwargs):
        return gym.make_vec(spec, num_envs=2, vectorization_mode="sync", **kwargs)

    spec = dataclasses.replace(gym.spec(env_id), max_episode_steps=None)
    default = native(spec).unwrapped.horizon
    with_limit = dataclasses.replace(spec, max_episode_steps=default)
    assert gym.spec(env_id).max_episode_steps in (None, default)  # the registered spec
    for sp in (spec, with_limit):
        for kwargs, horizon in (
            ({"max_episode_steps": 7}, 7),
            ({"max_episode_steps": 7, "horizon": 5}, 5),
            ({"max_episode_steps": 9, "horizon": 12}, 9),
            ({"horizon": 12}, 12),
            ({"max_episode_steps": -1, "horizon": 6}, 6),
        ):
            venv = native(sp, **kwargs)
            assert venv.unwrapped.horizon == horizon, (sp.max_episode_steps, kwargs)
            assert venv.unwrapped.spec.kwargs.get("max_episode_steps") == kwargs.get(
                "max_episode_steps", sp.max_episode_steps
            )
            lengths = _episode_lengths(venv, 3 * horizon)
            assert lengths == [horizon, horizon], kwargs
            assert _episode_lengths(sync(sp, **kwargs), 3 * horizon) == lengths, kwargs
    assert native(with_limit, max_episode_steps=default + 50).unwrapped.horizon == default
    with pytest.raises(ValueError, match="max_episode_steps must be an integer >= 1; got 0"):
        native(spec, max_episode_steps=0)
    with pytest.raises(TypeError, match="max_episode_steps must be an integer >= 1; got '5'"):
        native(spec, max_episode_steps="5")


def _wrapped(venv, mode):
    """Gymnasium's vector wrappers (the ones that read the autoreset mode) over ``venv``."""
    from gymnasium.wrappers import vector as vw

    venv = vw.NormalizeReward(vw.RecordEpisodeStatistics(venv))
    if mode == AutoresetMode.NEXT_STEP:  # the only mode NormalizeObservation supports
        venv = vw.NormalizeObservation(venv)
    return vw.DictInfoToList(venv)


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@pytest.mark.parametrize("env_id", ["obsgym/MultirateEstimate-v0", "obsgym/GPSWheelGain-v0"])
def test_gymnasium_vector_wrappers_see_the_sync_env(env_id: str, mode) -> None:
    """Episode statistics, normalised rewards and observations, list infos: as over sync."""
    native = _wrapped(_native(env_id, mode), mode)
    sync = _wrapped(
        gym.make_vec(
            env_id,
            num_envs=N,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": mode},
            horizon=HORIZON,
        ),
        mode,
    )
    native.reset(seed=SEED)
    sync.reset(seed=SEED)
    actions = _actions(env_id, native.single_action_space.shape[0])
    episodes = 0
    for t in range(STEPS):
        obs, rewards, _, _, infos = native.step(actions[t])
        obs_s, rewards_s, _, _, infos_s = sync.step(actions[t])
        _close(obs, obs_s, f"step {t}: obs", obs=True)
        _close(rewards, rewards_s, f"step {t}: normalised rewards")
        for i, (inf, inf_s) in enumerate(zip(infos, infos_s, strict=True)):
            assert set(inf) == set(inf_s), f"step {t}, sub-env {i}"
            if "episode" in inf_s:
                episodes += 1
                _close(inf["episode"]["r"], inf_s["episode"]["r"], f"step {t}: return")
                assert inf["episode"]["l"] == inf_s["episode"]["l"], f"step {t}: length"
    assert episodes >= N


def test_reset_mask_leaves_the_options_alone_so_wrappers_reset_those_rows_only() -> None:
    """``reset(options=...)`` does not pop ``reset_mask`` (``SyncVectorEnv`` does).

    So ``RecordEpisodeStatistics`` above the env sees the mask and keeps the
    running episodes' statistics: every episode's return and length are its own
    (summed here from the raw rewards). Over ``SyncVectorEnv`` the popped mask
    makes the wrapper clear every row's statistics on each partial reset
    (Gymnasium pull request #1696).
    """
    from gymnasium.wrappers import vector as vw

    venv = vw.RecordEpisodeStatistics(_native("obsgym/GPSWheelGain-v0", AutoresetMode.DISABLED))
    venv.reset(seed=SEED)
    actions = _actions("obsgym/GPSWheelGain-v0", venv.single_action_space.shape[0])
    returns, lengths = np.zeros(N), np.zeros(N, dtype=int)
    checked = 0
    for t in range(STEPS):
        _, rewards, terminated, truncated, info = venv.step(actions[t])
        returns += rewards
        lengths += 1
        done = terminated | truncated
        if done.any():
            ep = info["episode"]
            np.testing.assert_allclose(ep["r"][done], returns[done], rtol=1e-12)
            np.testing.assert_array_equal(ep["l"][done], lengths[done])
            checked += int(done.sum())
            venv.reset(options={"reset_mask": done.copy()})
            returns[done], lengths[done] = 0.0, 0
    assert checked > N  # the diverging sub-env ends several episodes while the others run
    options = {"reset_mask": np.array([True, False, False]), "other": 1}
    venv.unwrapped.reset(options=options)
    assert set(options) == {"reset_mask", "other"}


@pytest.mark.parametrize("mode", ALL_MODES, ids=lambda m: m.value)
def test_a_pickled_native_env_goes_on_as_the_original(mode) -> None:
    import pickle

    venv = _native("obsgym/OutlierGain-v0", mode)
    venv.reset(seed=SEED)
    actions = _actions("obsgym/OutlierGain-v0", venv.single_action_space.shape[0])
    for t in range(3):
        venv.step(actions[t])
    copy = pickle.loads(pickle.dumps(venv))
    assert copy.unwrapped.np_random_seed == venv.unwrapped.np_random_seed
    for t in range(3, HORIZON + 5):  # across the end of the episodes
        out, out_copy = venv.step(actions[t]), copy.step(actions[t])
        _close(out[0], out_copy[0], f"step {t}: obs", obs=True)
        _close(out[1], out_copy[1], f"step {t}: rewards")
        _same_info(out_copy[4], out[4], f"step {t}: info")
        done = out[2] | out[3]
        if mode == AutoresetMode.DISABLED and done.any():
            venv.reset(options={"reset_mask": done.copy()})
            copy.reset(options={"reset_mask": done.copy()})


def test_native_env_renders_rgb_array_only() -> None:
    from baselines.errors import UnsupportedRenderModeError

    match = r"render_mode must be None or one of \['rgb_array'\] .* got 'ansi'"
    with pytest.raises(UnsupportedRenderModeError, match=match):
        gym.make_vec("obsgym/LTIGain-v0", render_mode="ansi")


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
BATCH, SHORT = 4, 40


def _estimator_cases() -> list[tuple[str, str]]:
    return [
        (name, est)
        for name in BASELINE_SCENARIOS
        for est in available_estimators(presets.scenario(name))
    ]


@pytest.mark.parametrize("scenario_name, estimator", _estimator_cases())
def test_baseline_batch_filter_equals_single_episodes(scenario_name: str, estimator: str) -> None:
    sc = presets.scenario(scenario_name, horizon=SHORT)
    ep = sc.generate(np.random.default_rng(5), n_episodes=BATCH)
    runner = available_estimators(sc)[estimator].build()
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
