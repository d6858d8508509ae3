"""The MSE-in-dB evaluation callback for rl-zoo3's ``callback:`` key.

rl-zoo3 builds a callback from its dotted name and keyword arguments, before the model
exists::

    callback:
      - train.sb3.zoo_callback.ZooMSEEvalCallback: {eval_freq: 20000, n_eval_episodes: 64}

:class:`ZooMSEEvalCallback` reads the rest from the training env when training starts
(the id and kwargs of its ``spec``, the policy's obsgym wrappers,
:attr:`train.sb3.gym_wrappers.ObsgymWrapper.obsgym_wrappers`, the model's
``VecNormalize``) and evaluates as ``obsgym train`` does
(:class:`train.sb3.callbacks.MSEEvalCallback`).
"""

from __future__ import annotations

from pathlib import Path

from train.config import N_EVAL_EPISODES, VALIDATION_SEED
from train.errors import ConfigError
from train.sb3.callbacks import MSEEvalCallback

__all__ = ["ZooMSEEvalCallback"]


class ZooMSEEvalCallback(MSEEvalCallback):
    """MSE evaluation of an rl-zoo3 (or any SB3) run on an obsgym id.

    rl-zoo3 keeps its own ``best_model.zip`` (highest mean reward); the model of lowest
    validation MSE is ``best_mse_model.pt`` in ``log_path``.

    Parameters
    ----------
    eval_freq : int, optional
        Total env steps between evaluations (divided by the training env's ``n_envs``);
        default a tenth of the budget, at least 10 000.
    n_eval_episodes : int
        Validation episodes per evaluation (seeds ``seed, seed + 1, ...``).
    seed : int
        First validation seed (:data:`train.config.VALIDATION_SEED`).
    log_path : str, optional
        Folder for ``eval_history.csv`` / ``.json`` and ``best_mse_model.pt`` (none if None).
    verbose : int
    """

    best_model_name = "best_mse_model.pt"
    #: rl-zoo3 runs no final evaluation of ours: an evaluation falls due and runs at once.
    defer_to_rollout_start = False

    def __init__(
        self,
        eval_freq: int | None = None,
        n_eval_episodes: int = N_EVAL_EPISODES,
        seed: int | None = None,
        log_path: str | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(
            "",
            {},
            eval_freq=0,
            n_episodes=n_eval_episodes,
            seed=VALIDATION_SEED if seed is None else seed,
            run_dir=None if log_path is None else Path(log_path),
            verbose=verbose,
        )
        if eval_freq is not None and int(eval_freq) <= 0:
            raise ConfigError(
                f"eval_freq must be a positive number of env steps; got {eval_freq!r}"
            )
        if self.n_episodes <= 0:
            raise ConfigError(
                f"n_eval_episodes must be a positive integer; got {n_eval_episodes!r}"
            )
        self.total_eval_freq = None if eval_freq is None else int(eval_freq)

    def _init_callback(self) -> None:
        env = self.training_env
        spec = env.get_attr("spec", [0])[0]
        if spec is None or not str(spec.id).startswith("obsgym/"):
            raise ConfigError(
                "ZooMSEEvalCallback evaluates obsgym ids; the training env is "
                f"{getattr(spec, 'id', None)!r}"
            )
        self.env_id = str(spec.id)
        self.env_kwargs = {k: v for k, v in dict(spec.kwargs).items() if k != "render_mode"}
        try:
            wrappers = env.get_attr("obsgym_wrappers", [0])[0]
        except AttributeError:
            wrappers = []
        self.policy_io = {"env_wrapper": wrappers}
        self.normalizer = self.model.get_vec_normalize_env()
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)

    def _on_training_start(self) -> None:
        total = int(self.locals.get("total_timesteps", 0))
        every = self.total_eval_freq or max(total // 10, 10_000)
        self.eval_freq = max(every // self.training_env.num_envs, 1)
