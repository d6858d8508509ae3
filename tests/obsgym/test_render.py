"""``render_mode="rgb_array"``: frames of every id, single and vector, and RecordVideo."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from baselines.errors import UnsupportedRenderModeError
from obsgym.envs import render
from tests.test_light_core import BLOCKER, ROOT

SHAPE = (render.FRAME_HEIGHT, render.FRAME_WIDTH, 3)


def _count(frame: np.ndarray, color: tuple[int, int, int]) -> int:
    """Pixels of exactly ``color``."""
    return int(np.all(frame == np.array(color, dtype=np.uint8), axis=-1).sum())


def _bar(frame: np.ndarray) -> int:
    """Pixels of the progress bar that are filled."""
    return _count(frame[: render._MARGIN + render._BAR], render._BAR_COLOR)


def test_every_id_registers_rgb_array(env_id: str) -> None:
    spec = gym.spec(env_id)
    env = gym.make(env_id)
    metadata = env.unwrapped.metadata
    assert {"ansi", "rgb_array"} <= set(metadata["render_modes"]), spec.id
    assert metadata["render_fps"] > 0
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    assert "rgb_array" in venv.metadata["render_modes"] and venv.metadata["render_fps"] > 0


def test_frames_of_every_id_grow_with_the_episode(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.action_space.seed(0)
    frames = [env.render()]
    for _ in range(3):
        for _ in range(5):
            # Small actions: no Gain env diverges (its episode would end).
            env.step(0.1 * env.action_space.sample())
        frames.append(env.render())
    for frame in frames:
        assert frame.shape == SHAPE and frame.dtype == np.uint8
    # No estimate before the first step; the agent's estimate from the first step on.
    assert _count(frames[0], render._ESTIMATE) == 0
    assert _count(frames[1], render._ESTIMATE) > 0
    assert _count(frames[0], render._TRUE) > 0
    bars = [_bar(frame) for frame in frames]
    assert bars[0] == 0 and bars[1] < bars[2] < bars[3], bars
    for before, after in itertools.pairwise(frames):
        assert not np.array_equal(before, after)
    venv = gym.make_vec(
        env_id, num_envs=2, vectorization_mode="vector_entry_point", render_mode="rgb_array"
    )
    venv.reset(seed=0)
    first = venv.render()
    venv.step(np.zeros(venv.action_space.shape, dtype=np.float32))
    second = venv.render()
    assert len(first) == len(second) == 2
    for a, b in zip(first, second, strict=True):
        assert a.shape == b.shape == SHAPE and a.dtype == b.dtype == np.uint8
        assert _bar(a) == 0 < _bar(b)


def test_frame_before_reset_is_blank() -> None:
    env = gym.make("obsgym/LTIGain-v0", render_mode="rgb_array").unwrapped
    frame = env.render()
    assert frame.shape == SHAPE and bool((frame == 255).all())


def test_outliers_and_samples_are_marked() -> None:
    """Red squares exactly when an outlier has been sampled; none on an outlier-free id."""
    env = gym.make("obsgym/OutlierEstimate-v0", render_mode="rgb_array")
    assert env.unwrapped.p <= render.MAX_OUTPUT_PANELS  # every channel has its panel
    seen_outlier = False
    for seed in range(20):
        _, info = env.reset(seed=seed)
        outliers = bool(np.any(info["outlier"] & info["mask"]))
        for _ in range(30):
            _, _, _, _, info = env.step(env.action_space.sample())
            outliers |= bool(np.any(info["outlier"] & info["mask"]))
        frame = env.render()
        assert (_count(frame, render._OUTLIER) > 0) == outliers, seed
        assert _count(frame, render._SAMPLE) > 0
        seen_outlier |= outliers
    assert seen_outlier
    env = gym.make("obsgym/LTIEstimate-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(30):
        env.step(env.action_space.sample())
    assert _count(env.render(), render._OUTLIER) == 0


def test_multirate_samples_follow_the_schedule() -> None:
    """y1 is sampled every 2nd step, y2 every 6th: about three times as many y1 markers."""
    env = gym.make("obsgym/MultirateEstimate-v0", render_mode="rgb_array")
    env.reset(seed=0)
    masks = []
    for _ in range(119):
        _, _, _, _, info = env.step(env.action_space.sample())
        masks.append(info["mask"])
    counts = np.sum(masks, axis=0)
    frame = env.render()
    n = env.unwrapped.n
    layout = render._panels(min(n, render.MAX_STATE_PANELS) + 2)
    marks = [_count(frame[top : top + height], render._SAMPLE) for top, height in layout[-2:]]
    # Every sample is a 3 x 3 square, 4.8 or more pixels from the next: they do not
    # overlap (unless clipped at a panel's edge).
    assert 2.5 < counts[0] / counts[1] < 3.5
    for j in range(2):
        assert 0.8 * 9 * counts[j] <= marks[j] <= 9 * counts[j], (j, marks, counts)


@pytest.mark.parametrize("env_id", ["obsgym/LTIGain-v0", "obsgym/OutlierEstimate-v0"])
def test_vector_frames_are_the_single_envs_frames(env_id: str) -> None:
    """Sub-env i's frame is the single env's of seed + i after the same actions."""
    N, steps, seed = 3, 25, 7
    venv = gym.make_vec(
        env_id, num_envs=N, vectorization_mode="vector_entry_point", render_mode="rgb_array"
    )
    venv.reset(seed=seed)
    # Small actions: no Gain row diverges (its episode would end).
    actions = np.random.default_rng(0).uniform(-0.1, 0.1, (steps, *venv.action_space.shape))
    for a in actions:
        venv.step(a.astype(np.float32))
    frames = venv.render()
    assert isinstance(frames, tuple) and len(frames) == N
    for called in (venv.call("render"), [f() for f in venv.get_attr("render")]):
        assert all(np.array_equal(a, b) for a, b in zip(called, frames, strict=True))
    for i in range(N):
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=seed + i)
        for a in actions:
            env.step(a[i].astype(np.float32))
        single = env.render()
        assert frames[i].shape == SHAPE and frames[i].dtype == np.uint8
        # The same trajectories up to the order of floating-point sums: a pixel may round
        # differently.
        differ = np.any(frames[i] != single, axis=-1).mean()
        assert differ < 1e-3, (i, differ)
        sync = gym.make_vec(env_id, num_envs=1, vectorization_mode="sync", render_mode="rgb_array")
        sync.reset(seed=seed + i)
        for a in actions:
            sync.step(a[i : i + 1].astype(np.float32))
        (sync_frame,) = sync.render()
        assert np.any(sync_frame != single, axis=-1).mean() < 1e-3


def test_vector_render_without_mode_and_refused_modes() -> None:
    venv = gym.make_vec("obsgym/LTIGain-v0", num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    assert venv.render() is None and venv.call("render") == (None, None)
    with pytest.raises(UnsupportedRenderModeError, match=r"render_mode must be None or one of"):
        gym.make_vec("obsgym/LTIGain-v0", num_envs=2, render_mode="human")
    with (
        pytest.warns(UserWarning, match="not in the possible render_modes"),
        pytest.raises(UnsupportedRenderModeError, match="render_mode must be one of"),
    ):
        gym.make("obsgym/LTIGain-v0", render_mode="depth_array")


def test_vector_frames_follow_autoreset() -> None:
    """An ended sub-env's next frame is its new episode's (SAME_STEP): an empty bar."""
    from gymnasium.vector import AutoresetMode

    venv = gym.make_vec(
        "obsgym/LTIEstimate-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        render_mode="rgb_array",
        horizon=10,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    venv.reset(seed=0)
    a = np.zeros(venv.action_space.shape, dtype=np.float32)
    for _ in range(9):
        venv.step(a)
    assert all(_bar(frame) > 0 for frame in venv.render())
    *_, truncated, _ = venv.step(a)
    assert truncated.all()
    assert all(_bar(frame) == 0 for frame in venv.render())


def test_record_video_writes_a_video(tmp_path: Path) -> None:
    import imageio_ffmpeg  # moviepy's dependency (the test extra installs moviepy)

    horizon = 20
    env = gym.make("obsgym/MultirateGain-v0", render_mode="rgb_array", horizon=horizon)
    folder = tmp_path / "videos"
    env = gym.wrappers.RecordVideo(
        env, str(folder), episode_trigger=lambda episode: episode == 0, disable_logger=True
    )
    env.reset(seed=0)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(env.action_space.sample() * 0.1)
        done = terminated or truncated
    env.close()
    videos = sorted(folder.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(videos[0]))
    assert frames == horizon + 1  # the reset frame and one per step
    reader = imageio_ffmpeg.read_frames(str(videos[0]))
    width, height = next(reader)["size"]
    reader.close()
    assert (height, width) == SHAPE[:2]


def test_light_core_renders_without_matplotlib() -> None:
    script = BLOCKER + (
        "import gymnasium as gym, numpy as np, obsgym\n"
        "env = gym.make('obsgym/GPSWheelGain-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "env.step(env.action_space.sample())\n"
        "frame = env.render()\n"
        "venv = gym.make_vec('obsgym/MismatchEstimate-v0', num_envs=2,\n"
        "    vectorization_mode='vector_entry_point', render_mode='rgb_array')\n"
        "venv.reset(seed=0)\n"
        "frames = venv.render()\n"
        "print('frames', frame.shape, frame.dtype, len(frames))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"frames {SHAPE} uint8 2" in done.stdout
