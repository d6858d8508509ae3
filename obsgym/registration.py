"""The registered environment ids and their documentation (one table, one place).

``import obsgym`` calls :func:`register_envs`, which is idempotent. Each id is
an env class plus keyword arguments: variants differ only in kwargs. The table
holds constants only (entry points as strings, each scenario's horizon and
whether it has unknowns), so registering builds no scenario and imports no env.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

__all__ = ["ENV_SPECS", "EnvInfo", "env_ids", "register_envs"]


@dataclass(frozen=True)
class EnvInfo:
    """Documentation of one registered id (used by ``obsgym list`` and the README)."""

    id: str
    kind: str  # "estimate" or "gain"
    scenario: str
    #: The scenario's horizon (``presets.scenario(scenario).horizon``).
    horizon: int
    #: Whether the scenario draws unknowns per episode (an ``UncertainScenario``).
    unknowns: bool
    plant: str
    sensing: str
    noise: str
    reference: str
    kwargs: tuple[tuple[str, Any], ...] = ()
    #: A module of its own entry points (``make_<kind>_env``, ``make_<kind>_vector_env``).
    factory: str | None = None

    @property
    def entry_point(self) -> str:
        if self.factory is not None:
            return f"{self.factory}:make_{self.kind}_env"
        return {
            "estimate": "obsgym.envs.estimate:EstimateEnv",
            "gain": "obsgym.envs.gain:GainEnv",
        }[self.kind]

    @property
    def max_episode_steps(self) -> int:
        """The horizon of the id's scenario: what its spec declares (``TimeLimit``'s limit)."""
        return self.horizon

    @property
    def registered_kwargs(self) -> dict[str, Any]:
        """The id's keyword arguments; an id with unknowns refuses a scenario without them."""
        kwargs = dict(self.kwargs)
        if self.unknowns:
            kwargs["require_unknowns"] = True
        return kwargs

    @property
    def vector_entry_point(self) -> str:
        if self.factory is not None:
            return f"{self.factory}:make_{self.kind}_vector_env"
        return {
            "estimate": "obsgym.envs.vector:EstimateVectorEnv",
            "gain": "obsgym.envs.vector:GainVectorEnv",
        }[self.kind]


def _pair(
    name: str,
    scenario: str,
    horizon: int,
    plant: str,
    sensing: str,
    noise: str,
    reference: str,
    estimate_kwargs: tuple[tuple[str, Any], ...] = (),
    gain_kwargs: tuple[tuple[str, Any], ...] = (),
    version: int = 0,
    unknowns: bool = False,
) -> list[EnvInfo]:
    extra = {"estimate": estimate_kwargs, "gain": gain_kwargs}
    return [
        EnvInfo(
            f"obsgym/{name}{kind.capitalize()}-v{version}",
            kind,
            scenario,
            horizon,
            unknowns,
            plant,
            sensing,
            noise,
            reference,
            (("scenario", scenario), *extra[kind]),
        )
        for kind in ("estimate", "gain")
    ]


# Uncertain models (obsgym.uncertain): per-episode unknowns theta, clairvoyant yardstick.
# Gain envs run their observer with the nominal model.
UNCERTAIN_SPECS: list[EnvInfo] = (
    _pair(
        "Mismatch",
        "mismatch",
        200,
        "mass_spring_damper, unknown k ~ U[0.5, 4.5] N/m, c ~ U[0.1, 0.9] N s/m",
        "every step",
        "Gaussian (position noise std 0.1)",
        "clairvoyant Kalman filter (knows theta)",
        unknowns=True,
    )
    + _pair(
        "NoiseShift",
        "noise_shift",
        200,
        "second_order (seed 000), unknown Q and R factors ~ log-U[-10, +10] dB",
        "every step",
        "Gaussian, scaled per episode",
        "clairvoyant Kalman filter (knows theta)",
        unknowns=True,
    )
    + [
        # n, m, p and spectral_radius are arguments (obsgym.random_plant_envs).
        dataclasses.replace(spec, factory="obsgym.random_plant_envs")
        for spec in _pair(
            "RandomPlant",
            "random_plant_observable",
            200,
            "random stable plant per episode in observability form (n=3, p=1, "
            "spectral radius ~ U[0.5, 0.95])",
            "every step",
            "Gaussian",
            "clairvoyant Kalman filter (knows the plant)",
            # v1: the plant in observability canonical form, so that the data identify the
            # state; see the env's Version History.
            version=1,
            unknowns=True,
        )[:1]
    ]
    + [
        # The KalmanNet papers' linear canonical model and its observation mismatch.
        # Estimate ids only: on this random-walk plant a Gain env's float32 gain actions
        # reproduce the reference filter to about 4e-4 relative, not to 1e-5.
        dataclasses.replace(spec, factory="obsgym.canonical_envs")
        for spec in _pair(
            "Canonical",
            "canonical",
            100,
            "linear_canonical (KalmanNet, IEEE TSP 2022): F = [[1, 1], [0, 1]], H = I",
            "every step",
            "Gaussian (q^2 = 0.01, r^2 = 1)",
            "Kalman filter (time-varying)",
            unknowns=True,
        )
        + _pair(
            "CanonicalRotated",
            "canonical_rotated",
            100,
            "linear_canonical, true H rotated by 10 degrees (nominal H = I)",
            "every step",
            "Gaussian (q^2 = 0.01, r^2 = 1)",
            "clairvoyant Kalman filter (knows the rotation)",
            unknowns=True,
        )
        if spec.kind == "estimate"
    ]
)

ENV_SPECS: tuple[EnvInfo, ...] = tuple(
    _pair(
        "LTI",
        "lti",
        200,
        "second_order (seed 000)",
        "every step",
        "Gaussian",
        "Kalman filter (time-varying)",
    )
    + _pair(
        "Multirate",
        "multirate",
        240,
        "okajima_multirate (IEEE Access 2023)",
        "y1 /2, y2 /6 (M = 6)",
        "Gaussian",
        "Kalman filter (time-varying, periodic)",
        gain_kwargs=(("gain_scale", 4.0),),
    )
    + _pair(
        "Outlier",
        "outlier",
        300,
        "mcv_outlier (SICE JCMSI 2021)",
        "every step",
        "uniform + scheduled and random outliers",
        "Kalman filter (covariance-matched)",
        # The chi-square-gated Kalman filter's gains reach about 4.7 normalised units
        # after rejected samples: 10 lets the best outlier baseline act as a gain.
        gain_kwargs=(("gain_scale", 10.0),),
    )
    + _pair(
        "Robust",
        "robust",
        200,
        "mass_spring_damper (ZOH 0.1 s)",
        "every step",
        "bounded: uniform / sinusoid at Kalman peak / steps",
        "H-infinity filter",
        estimate_kwargs=(("action_scale", 8.0),),
        # v1: the sinusoid's frequency comes from the scaled disturbance model
        # (G sqrt(Q), D sqrt(R)); see the envs' Version History.
        version=1,
    )
    + _pair(
        "GPSWheel",
        "gps_wheel",
        200,
        "gps_wheel",
        "GPS /10, wheel every step",
        "Gaussian",
        "Kalman filter (time-varying, periodic)",
        gain_kwargs=(("gain_scale", 3.0),),
    )
    + UNCERTAIN_SPECS
)


def env_ids() -> tuple[str, ...]:
    """Every registered obsgym id."""
    return tuple(spec.id for spec in ENV_SPECS)


def register_envs() -> None:
    """Register every id of :data:`ENV_SPECS` (idempotent).

    Each spec declares ``max_episode_steps`` = the scenario's horizon, so
    ``gym.make`` adds ``TimeLimit(horizon)`` and wrappers that need the episode
    length (``TimeAwareObservation``) work. The episode length is then
    ``min(horizon, max_episode_steps)`` in every mode (``TimeLimit`` in a
    single or ``sync`` env, the native vector env's own cap): a shorter
    ``horizon=`` ends episodes earlier by itself; a longer one also needs
    ``max_episode_steps=`` (the same value, or ``-1`` for no ``TimeLimit``).
    """
    for spec in ENV_SPECS:
        if spec.id in gym.registry:
            continue
        gym.register(
            id=spec.id,
            entry_point=spec.entry_point,
            vector_entry_point=spec.vector_entry_point,
            max_episode_steps=spec.max_episode_steps,
            kwargs=spec.registered_kwargs,
        )
