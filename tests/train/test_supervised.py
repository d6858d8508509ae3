"""The supervised path (train/supervised/): KalmanNet, the GRU filter, training, weights, runs.

Oracles:

- KalmanNet with its learned gain replaced by the Kalman gains ``K_ref`` is
  the time-varying Kalman filter: equal to ``KalmanFilter.filter`` to 1e-12
  (float64) on a one-rate, a multirate and an outlier id;
- masks: changing the values of unsampled channels changes no estimate (both
  models, at random initial weights, where every weight is non-zero);
- a tiny run per algorithm is bit-identical for a seed (weights, validation,
  report-path evaluation), and its evaluation through the env equals the
  runner's own ``filter`` on the same episodes (up to the float32 rounding of
  observations and the float32 network);
- weights load only through ``torch.load(weights_only=True)``: a pickled
  payload is refused before it runs, a corrupted file names itself.
"""

from __future__ import annotations

import json
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.errors import DimensionError
from baselines.protocol import Estimator
from obsgym import datasets
from train.cli import main
from train.errors import ConfigError, RunFolderError
from train.evaluation.evaluate import evaluate_run, find_runs, load_run
from train.runs.config import resolve_run_config
from train.runs.hyperparams import resolve_device
from train.runs.interrupts import TrainingInterrupted
from train.supervised.data import EpisodeDataset, episode_loader
from train.supervised.models import GRUFilter, KalmanNet, PlantModel
from train.supervised.runner import load_estimator, load_weights
from train.supervised.train import normalised_loss, train_run

TINY = {"n_train_episodes": 16, "batch_size": 8, "eval_freq": 1600, "n_eval_episodes": 8}
ARCH = {"kalmannet": {"out_mult": 4}, "gru": {"hidden_size": 8}}


def _source(env_id: str, horizon: int | None = None) -> datasets.EpisodeSource:
    return datasets.EpisodeSource(env_id, **({"horizon": horizon} if horizon else {}))


def _tensors(data: datasets.EpisodeData, dtype: torch.dtype = torch.float64):
    return (
        torch.tensor(data.y, dtype=dtype),
        torch.tensor(data.u, dtype=dtype),
        torch.tensor(data.mask),
    )


@pytest.mark.parametrize(
    "env_id", ["LTIEstimate-v0", "MultirateEstimate-v0", "OutlierEstimate-v0", "GPSWheelGain-v0"]
)
def test_kalmannet_with_the_kalman_gain_is_the_kalman_filter(env_id: str) -> None:
    source = _source(env_id)
    data = source.episodes([11, 12, 13])
    net = KalmanNet(PlantModel.from_problem(source.problem), dtype=torch.float64)
    K = np.stack([source.problem.covariances(m)[1] for m in data.mask])
    x_hat, _ = net(*_tensors(data), gains=torch.tensor(K))
    kf = source.problem.kalman.filter(data.y, data.u, data.mask)
    scale = np.abs(kf).max()
    np.testing.assert_allclose(x_hat.numpy(), kf, rtol=0, atol=1e-12 * scale)
    # ... and, on Kalman-referenced ids, the env's reference estimate
    np.testing.assert_allclose(x_hat.numpy(), data.x_hat_ref, rtol=0, atol=1e-10 * scale)


@pytest.mark.parametrize("algo", ["kalmannet", "gru"])
def test_unsampled_channels_never_change_the_estimate(algo: str) -> None:
    source = _source("MultirateEstimate-v0", horizon=60)
    data = source.episodes([1, 2])
    model = PlantModel.from_problem(source.problem)
    torch.manual_seed(0)
    net = (
        KalmanNet(model, dtype=torch.float64)
        if algo == "kalmannet"
        else GRUFilter(model, hidden_size=16, dtype=torch.float64)
    )
    y, u, mask = _tensors(data)
    assert (~mask).any() and mask.any()
    x_hat, _ = net(y, u, mask)
    junk = torch.where(mask, y, 1e3 * torch.randn(y.shape, dtype=torch.float64))
    x_junk, _ = net(junk, u, mask)
    torch.testing.assert_close(x_junk, x_hat, rtol=0, atol=0)
    # the sampled values do matter (the test can fail)
    y2 = y.clone()
    y2[mask] += 1.0
    assert not torch.allclose(net(y2, u, mask)[0], x_hat)


def test_step_equals_filter_and_chunks_equal_whole() -> None:
    source = _source("MultirateEstimate-v0", horizon=30)
    data = source.episodes([4])
    torch.manual_seed(1)
    net = KalmanNet(PlantModel.from_problem(source.problem), dtype=torch.float64)
    y, u, mask = _tensors(data)
    whole, _ = net(y, u, mask)
    first, state = net(y[:, :13], u[:, :13], mask[:, :13])
    rest, _ = net(y[:, 13:], u[:, 13:], mask[:, 13:], state)
    torch.testing.assert_close(torch.cat([first, rest], dim=1), whole, rtol=0, atol=0)
    from train.supervised.runner import LearnedEstimator

    est = LearnedEstimator(net)
    assert isinstance(est, Estimator) and est.form == "filter" and est.n == 3
    est.reset()
    steps = np.stack([est.step(data.y[0, k], data.u[0, k], data.mask[0, k]) for k in range(30)])
    np.testing.assert_allclose(steps, est.filter(data.y[0], data.u[0], data.mask[0]), atol=1e-12)
    np.testing.assert_allclose(steps, whole[0].detach().numpy(), atol=1e-12)


def test_loader_and_loss() -> None:
    data = datasets.episodes("LTIEstimate-v0", seed=0, n_episodes=6)
    batches = list(episode_loader(data, batch_size=4, seed=3))
    assert [tuple(b["x"].shape) for b in batches] == [(4, 200, 2), (2, 200, 2)]
    again = list(episode_loader(data, batch_size=4, seed=3))
    torch.testing.assert_close(batches[0]["x"], again[0]["x"])
    ds = EpisodeDataset(data, torch.float64)
    b = ds.batch(torch.arange(6))
    x_ref = torch.tensor(data.x_hat_ref)
    # the loss is minus the env's mean reward: for the reference estimate, its mean ratio
    expected = np.mean(np.sum((data.x - data.x_hat_ref) ** 2, axis=-1) / data.mse_ref)
    assert float(normalised_loss(x_ref, b["x"], b["mse_ref"])) == pytest.approx(expected, 1e-12)


def _tiny_run(algo: str, root: Path, seed: int = 0, env: str = "LTIEstimate-v0"):
    cfg = resolve_run_config(
        algo,
        env,
        timesteps=4800,
        seed=seed,
        hyperparams={**TINY, **ARCH[algo]},
        env_kwargs={"horizon": 100},
        device="cpu",
    )
    return train_run(cfg, root, progress=False, command="test")


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["kalmannet", "gru"])
def test_tiny_run_is_deterministic_and_evaluates_like_its_runner(algo: str, tmp_path: Path) -> None:
    a = _tiny_run(algo, tmp_path / "a")
    b = _tiny_run(algo, tmp_path / "b")
    assert a.result["timesteps"] == 4800
    assert a.result["final_validation"] == b.result["final_validation"]
    wa, wb = load_weights(a.run_dir / "model.pt"), load_weights(b.run_dir / "model.pt")
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    for name in ("config.yml", "result.json", "eval_history.csv", "best_model.pt", "tb"):
        assert (a.run_dir / name).exists(), name
    runs = find_runs(tmp_path / "a")
    assert [r.path for r in runs] == [a.run_dir]
    ra = evaluate_run(runs[0], 6, seed=10_000)
    rb = evaluate_run(load_run(b.run_dir), 6, seed=10_000)
    np.testing.assert_array_equal(ra.x_hat, rb.x_hat)
    # the env scored the runner's own estimates on the report's episodes
    data = datasets.episodes("LTIEstimate-v0", seed=10_000, n_episodes=6, horizon=100)
    est = load_estimator(a.run_dir)
    np.testing.assert_allclose(ra.x, data.x, rtol=1e-9)
    x_hat = est.filter(data.y, data.u, data.mask)
    np.testing.assert_allclose(ra.x_hat, x_hat, rtol=1e-4, atol=1e-4 * np.abs(x_hat).max())
    assert np.isfinite(ra.ratios()).all()


@pytest.mark.slow
def test_cli_train_and_evaluate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["--env", "LTIEstimate-v0", "--timesteps", "1600", "--runs-dir", str(tmp_path)]
    hp = ["n_train_episodes=16", "batch_size=8", "n_eval_episodes=4", "hidden_size=4"]
    assert main(["train", "--algo", "gru", *args, "--no-progress", "--hyperparams", *hp]) == 0
    out = capsys.readouterr().out
    assert "1600 training sequence steps" in out and "validation MSE" in out
    (run,) = list((tmp_path / "obsgym_LTIEstimate-v0").iterdir())
    assert main(["evaluate", "--model", str(run), "--episodes", "3"]) == 0
    assert "gru (" in capsys.readouterr().out
    # applied to an id of other dimensions: a clear error
    assert main(["evaluate", "--model", str(run), "--env", "MultirateEstimate-v0"]) == 1
    err = capsys.readouterr().err
    assert "must have the dimensions the model was trained on (n=2, m=1, p=1)" in err
    with pytest.raises(DimensionError, match=r"got n=3, m=1, p=2"):
        load_estimator(run, env_id="obsgym/MultirateEstimate-v0")


@pytest.mark.parametrize(
    ("hp", "message"),
    [
        ("hidden_size=0", "hidden_size must be a positive integer; got 0"),
        ("learning_rate=-0.001", "learning_rate must be a positive finite number; got -0.001"),
        ("hidden_mult=0", "hyperparameters of gru must be among n_timesteps"),
        ("batch_size=2.5", "batch_size must be a positive integer; got 2.5"),
    ],
)
def test_bad_hyperparameters_refused_before_any_folder(
    hp: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["train", "--algo", "gru", "--env", "LTIEstimate-v0", "--runs-dir", str(tmp_path)]
    assert main([*argv, "--hyperparams", hp, "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not tmp_path.exists() or not any(tmp_path.iterdir())
    with pytest.raises(ConfigError, match="hidden_mult must be a positive integer"):
        resolve_run_config("kalmannet", "LTIEstimate-v0", hyperparams={"hidden_mult": 0})


def test_cuda_without_a_gpu_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    from train.errors import ConfigError

    with pytest.raises(ConfigError, match="device must be a GPU torch can see for --device cuda"):
        resolve_device("cuda")
    assert resolve_device("auto") == "cpu"
    assert main(["train", "--algo", "kalmannet", "--device", "cuda", "--no-progress"]) == 2


class _Payload:
    """Pickles to a call that would create a file: loading must never run it."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (Path.touch, (self.marker,))


def test_loading_refuses_a_pickled_payload(tmp_path: Path) -> None:
    marker = tmp_path / "executed"
    path = tmp_path / "model.pt"
    torch.save({"weight": torch.zeros(2), "evil": _Payload(marker)}, path)
    with pytest.raises(
        RunFolderError, match=re.escape(f"weights file {path} must be a state_dict")
    ):
        load_weights(path)
    assert not marker.exists()
    with open(path, "wb") as fh:  # a plain pickle, not even a torch file
        pickle.dump(_Payload(marker), fh, protocol=2)
    with pytest.raises(RunFolderError, match=re.escape(str(path))):
        load_weights(path)
    assert not marker.exists()


def test_corrupted_or_foreign_weights_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "model.pt"
    torch.save({"w": torch.ones(3)}, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(
        RunFolderError, match=re.escape(f"weights file {path} must be a state_dict")
    ):
        load_weights(path)
    torch.save([torch.ones(1)], path)
    with pytest.raises(RunFolderError, match="must hold a mapping of parameter names to tensors"):
        load_weights(path)
    with pytest.raises(RunFolderError, match="must exist"):
        load_weights(tmp_path / "missing.pt")


@pytest.mark.slow
def test_weights_that_do_not_fit_the_config_are_refused(tmp_path: Path) -> None:
    run = _tiny_run("gru", tmp_path)
    torch.save({"gru.weight_ih_l0": torch.zeros(3, 3)}, run.run_dir / "model.pt")
    with pytest.raises(RunFolderError, match=r"must fit the gru architecture of its config\.yml"):
        load_estimator(run.run_dir)


@pytest.mark.slow
def test_a_diverged_batch_is_skipped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import train.supervised.train as tr

    calls: list[int] = []
    real = tr.normalised_loss

    def diverging_once(x_hat: torch.Tensor, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        calls.append(1)
        loss = real(x_hat, x, m)
        return loss * float("nan") if len(calls) == 1 else loss

    monkeypatch.setattr(tr, "normalised_loss", diverging_once)
    run = _tiny_run("gru", tmp_path)
    assert run.result["skipped_batches"] == 1
    assert all(torch.isfinite(t).all() for t in load_weights(run.run_dir / "model.pt").values())
    assert np.isfinite(run.result["final_validation"]["mse_db"])


@pytest.mark.slow
def test_ctrl_c_keeps_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import train.supervised.train as tr

    calls: list[int] = []
    real = tr.normalised_loss

    def interrupted(x_hat: torch.Tensor, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(x_hat, x, m)

    monkeypatch.setattr(tr, "normalised_loss", interrupted)
    with pytest.raises(TrainingInterrupted) as ex:
        _tiny_run("gru", tmp_path)
    result = json.loads((ex.value.run_dir / "result.json").read_text())
    assert result["status"] == "interrupted" and result["timesteps"] == 2 * 8 * 100
    est = load_estimator(ex.value.run_dir)
    assert est.filter(np.zeros((5, 1)), np.zeros((5, 1))).shape == (5, 2)


@pytest.mark.parametrize("algo", ["kalmannet", "gru"])
def test_every_shipped_entry_is_a_registered_id_with_valid_hyperparameters(algo: str) -> None:
    import yaml

    from train.config import HYPERPARAMS_DIR, resolve_env_id

    table = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text(encoding="utf-8"))
    assert "default" in table
    for key in table:
        env_id = "obsgym/GPSWheelEstimate-v0" if key == "default" else key  # no entry
        assert resolve_env_id(env_id) == env_id
        cfg = resolve_run_config(algo, env_id, device="cpu")
        assert cfg.hyperparams_key == key
        # complete entries (rl-zoo semantics): nothing left to the defaults but env_kwargs
        assert set(table[key]) >= {"n_timesteps", "learning_rate", "batch_size", "eval_freq"}
