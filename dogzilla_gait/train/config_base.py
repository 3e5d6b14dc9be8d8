"""What every config of this package shares: the ``env:`` section and the held-out evaluation.

The ``env:`` section is checked against the env's keyword arguments (``EnvConfig`` is
generated from :class:`DogzillaGaitEnv`'s signature, ``ResidualEnvConfig`` from
:class:`DogzillaResidualEnv`'s, so the env's tunables are written down once).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Dict, Literal, Tuple

from dogzilla_gait.config import schema_fields
from dogzilla_gait.envs import COMMAND_ENV_ID, ENV_ID, RESIDUAL_ENV_ID
from dogzilla_gait.envs.command_env import DogzillaCommandEnv
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.envs.gait_spaces import check_target_speed
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv
from dogzilla_gait.errors import ConfigError

# The envs a train config can name in ``env.id`` (DogzillaGait-v1 when it names none).

ENV_CLASSES: Dict[str, type] = {
    ENV_ID: DogzillaGaitEnv,
    RESIDUAL_ENV_ID: DogzillaResidualEnv,
    COMMAND_ENV_ID: DogzillaCommandEnv,
}


def env_class(env_id: str) -> type:
    """The env class of an id in :data:`ENV_CLASSES`.

    Raises:
        ConfigError: an unknown id.
    """
    try:
        return ENV_CLASSES[env_id]
    except KeyError:
        raise ConfigError(
            f"env.id {env_id!r} is not an env of this project",
            f"choose one of {', '.join(ENV_CLASSES)}",
        ) from None


def _env_config_class(name: str, env_id: str) -> type:
    """A frozen dataclass: ``id`` plus exactly the env's keyword arguments."""
    cls_env = ENV_CLASSES[env_id]
    fields = [("id", Literal[env_id], field(default=env_id))]  # type: ignore[valid-type]
    fields += [
        (key, hint, field(default=default))
        for key, (hint, default) in schema_fields(cls_env.__init__).items()
    ]
    cls = dataclasses.make_dataclass(name, fields, frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = f"``id`` and the keyword arguments of {cls_env.__name__} (units: its docstring)."
    return cls


EnvConfig = _env_config_class("EnvConfig", ENV_ID)


ResidualEnvConfig = _env_config_class("ResidualEnvConfig", RESIDUAL_ENV_ID)
CommandEnvConfig = _env_config_class("CommandEnvConfig", COMMAND_ENV_ID)


def _env_kwargs(env: Any) -> Dict[str, Any]:
    kwargs = dataclasses.asdict(env)
    kwargs.pop("id")
    return kwargs


@dataclass(frozen=True)
class EvalConfig:
    """Held-out evaluation: the same seeds and target speeds for every method and run.

    Attributes:
        target_speeds_mps: V_ref values evaluated (and exported in ``best_gait.json``), m/s.
        seed: first episode seed; training envs use ``seed`` of the top level plus the env
            index, kept apart from these by choosing a large value here.
        episodes: episodes per target speed.
        cycles: gait cycles per episode.
    """

    target_speeds_mps: Tuple[float, ...] = (0.05, 0.10, 0.15, 0.20)
    seed: int = 100_000
    episodes: int = 1
    cycles: int = 10

    def __post_init__(self) -> None:
        if not self.target_speeds_mps:
            raise ValueError("target_speeds_mps needs at least one speed")
        for v in self.target_speeds_mps:
            check_target_speed(v, "target_speeds_mps")
        if self.episodes < 1 or self.cycles < 2:
            raise ValueError("episodes must be at least 1 and cycles at least 2")


@dataclass(frozen=True)
class EnvSection:
    """A config with a ``seed`` and an ``env`` section (the env's keyword arguments)."""

    seed: int = 0
    env: EnvConfig = EnvConfig()  # type: ignore[valid-type]

    def env_kwargs(self) -> Dict[str, Any]:
        """The env's keyword arguments (a fresh dict, without ``id``)."""
        return _env_kwargs(self.env)
