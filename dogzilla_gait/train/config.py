"""Schemas of the ``train`` and ``search`` configs: frozen, validated dataclasses.

The ``env:`` section of both is checked against :class:`DogzillaGaitEnv`'s keyword
arguments (``EnvConfig`` is generated from that signature, so the env's tunables are
written down once). The ``ppo:`` section uses the keys of rl-baselines3-zoo's
hyperparameter files. Strings are never ``eval``-ed: a linear schedule is written
``lin_3e-4``, an activation function by name.

The shared ``env:`` and ``eval:`` sections live in :mod:`.config_base`, the ``search`` and
``pareto`` schemas in :mod:`.study_config`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Literal, Optional, Sequence, Tuple, Union

from dogzilla_gait.config import apply_overrides, load_config, load_yaml
from dogzilla_gait.envs import COMMAND_ENV_ID, ENV_ID, RESIDUAL_ENV_ID
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.train.config_base import (
    CommandEnvConfig,
    EnvConfig,
    EvalConfig,
    ResidualEnvConfig,
    _env_kwargs,
    env_class,
)


def parse_schedule(value: Union[float, str], key: str) -> Tuple[str, float]:
    """``0.0003`` -> ("constant", 3e-4); ``"lin_3e-4"`` -> ("linear", 3e-4) (zoo notation)."""
    if isinstance(value, str):
        if not value.startswith("lin_"):
            raise ValueError(f"{key} = {value!r}: write a number or lin_<number>")
        try:
            return "linear", float(value[4:])
        except ValueError:
            raise ValueError(f"{key} = {value!r}: lin_ must be followed by a number") from None
    return "constant", float(value)


def schedule(value: Union[float, str]) -> Union[float, Callable[[float], float]]:
    """The SB3 form of a schedule: a float, or ``progress_remaining -> value``."""
    kind, initial = parse_schedule(value, "schedule")
    if kind == "constant":
        return initial
    return LinearSchedule(initial)


@dataclass(frozen=True)
class LinearSchedule:
    """``initial * progress_remaining`` (progress_remaining goes from 1 to 0)."""

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial


@dataclass(frozen=True)
class NormalizeConfig:
    """VecNormalize settings (``normalize: true`` means these defaults)."""

    norm_obs: bool = True
    norm_reward: bool = False
    clip_obs: float = 10.0
    clip_reward: float = 10.0


@dataclass(frozen=True)
class PolicyKwargs:
    """``policy_kwargs`` of the zoo files, with names instead of Python expressions."""

    net_arch: Union[Tuple[int, ...], Dict[str, Tuple[int, ...]]] = (64, 64)
    activation_fn: Literal["tanh", "relu", "elu", "leaky_relu"] = "tanh"
    log_std_init: float = 0.0
    ortho_init: bool = True

    def __post_init__(self) -> None:
        arch = self.net_arch
        layers = list(arch.values()) if isinstance(arch, dict) else [arch]
        if isinstance(arch, dict) and set(arch) - {"pi", "vf"}:
            raise ValueError("net_arch as a mapping takes the keys pi and vf")
        for sizes in layers:
            if not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in sizes):
                raise ValueError(f"net_arch {arch!r}: layer sizes must be positive integers")

    def to_sb3(self) -> Dict[str, Any]:
        """The ``policy_kwargs`` dict SB3 takes."""
        import torch.nn as nn

        activations = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        arch = self.net_arch
        net_arch: Any = (
            {k: list(v) for k, v in arch.items()} if isinstance(arch, dict) else list(arch)
        )
        return {
            "net_arch": net_arch,
            "activation_fn": activations[self.activation_fn],
            "log_std_init": self.log_std_init,
            "ortho_init": self.ortho_init,
        }


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters, keyed like rl-baselines3-zoo's ``hyperparams/ppo.yml``."""

    n_timesteps: int = 50_000
    policy: Literal["MlpPolicy"] = "MlpPolicy"
    n_envs: int = 2
    vec_env: Literal["subproc", "workers", "dummy"] = "subproc"
    n_steps: int = 256
    batch_size: int = 64
    gamma: float = 0.9
    learning_rate: Union[float, str] = 3e-4
    ent_coef: float = 0.0
    clip_range: Union[float, str] = 0.2
    n_epochs: int = 10
    gae_lambda: float = 0.95
    max_grad_norm: float = 0.5
    vf_coef: float = 0.5
    target_kl: Optional[float] = None
    normalize: Union[bool, NormalizeConfig] = True
    policy_kwargs: PolicyKwargs = PolicyKwargs()

    def __post_init__(self) -> None:
        parse_schedule(self.learning_rate, "learning_rate")
        parse_schedule(self.clip_range, "clip_range")
        for name in ("n_timesteps", "n_envs", "n_steps", "n_epochs"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} = {getattr(self, name)} must be at least 1")
        if not 1 < self.batch_size <= self.n_steps * self.n_envs:
            raise ValueError(
                f"batch_size = {self.batch_size} must be in [2, n_steps * n_envs = "
                f"{self.n_steps * self.n_envs}]"
            )
        if not (0.0 < self.gamma <= 1.0 and 0.0 <= self.gae_lambda <= 1.0):
            raise ValueError("gamma must be in (0, 1] and gae_lambda in [0, 1]")

    @property
    def normalize_config(self) -> Optional[NormalizeConfig]:
        """The VecNormalize settings, or None without normalisation."""
        if isinstance(self.normalize, NormalizeConfig):
            return self.normalize
        return NormalizeConfig() if self.normalize else None


@dataclass(frozen=True)
class GaitExportConfig:
    """How a policy becomes a fixed gait: run it ``cycles`` cycles, average the last ones."""

    cycles: int = 10
    average_last: int = 5

    def __post_init__(self) -> None:
        if not 1 <= self.average_last <= self.cycles:
            raise ValueError("average_last must be in [1, cycles]")


@dataclass(frozen=True)
class TrainConfig:
    """Everything ``train`` reads. ``seed`` can also come from ``--seed``."""

    seed: int = 0
    torch_threads: int = 1
    eval_freq_timesteps: int = 5000
    checkpoint_freq_timesteps: int = 10_000
    env: EnvConfig = EnvConfig()  # type: ignore[valid-type]
    ppo: PPOConfig = PPOConfig()
    eval: EvalConfig = EvalConfig()
    gait_export: GaitExportConfig = GaitExportConfig()

    def __post_init__(self) -> None:
        if self.torch_threads < 1:
            raise ValueError("torch_threads must be at least 1")

    @property
    def env_id(self) -> str:
        """The Gymnasium id of the env this config trains in (``env.id``)."""
        return self.env.id

    def env_kwargs(self) -> Dict[str, Any]:
        """The env's keyword arguments (a fresh dict, without ``id``)."""
        return _env_kwargs(self.env)

    def make_env(self, **overrides: Any) -> Any:
        """A new env of ``env.id`` with the config's arguments (``overrides`` replace some)."""
        kwargs = self.env_kwargs()
        kwargs.update(overrides)
        return env_class(self.env_id)(**kwargs)


@dataclass(frozen=True)
class ResidualTrainConfig(TrainConfig):
    """A train config whose ``env`` is DogzillaResidual-v0 (``env.id: DogzillaResidual-v0``)."""

    env: ResidualEnvConfig = ResidualEnvConfig()  # type: ignore[valid-type]


def _check_env(config: Any, where: str) -> None:
    """The env itself accepts the config's env arguments (it checks more than their types)."""
    try:
        env_class(config.env.id)(**config.env_kwargs()).close()
    except ConfigError as exc:
        raise ConfigError(f"{where}: env: {exc.cause}", exc.fix) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: env: {exc}", "fix the env section") from None


@dataclass(frozen=True)
class CommandTrainConfig(TrainConfig):
    """A train config whose ``env`` is DogzillaCommand-v0 (``env.id: DogzillaCommand-v0``).

    Its held-out evaluation is the residual one (episodes on ``eval.seed``..., a command
    drawn per seed); the command env has no target speed, so the evaluator's target-speed
    override is dropped.
    """

    env: CommandEnvConfig = CommandEnvConfig()  # type: ignore[valid-type]

    def make_env(self, **overrides: Any) -> Any:
        """A new DogzillaCommand-v0 (a ``target_speed_range_mps`` override is ignored)."""
        overrides.pop("target_speed_range_mps", None)
        return super().make_env(**overrides)


TRAIN_SCHEMAS: Dict[str, type] = {
    ENV_ID: TrainConfig,
    RESIDUAL_ENV_ID: ResidualTrainConfig,
    COMMAND_ENV_ID: CommandTrainConfig,
}


def load(schema: type, path: Optional[Union[str, Path]], overrides: Sequence[str] = ()) -> Any:
    """A YAML file plus ``--set`` overrides as a validated ``schema``, the env checked too.

    For :class:`TrainConfig`, ``env.id`` picks the env (and so the keys its section takes):
    a residual config loads as :class:`ResidualTrainConfig`.

    Raises:
        ConfigError: unknown or ill-typed key (named, with the file and the allowed keys),
            an unknown ``env.id``, or env arguments the env itself refuses.
    """
    if schema is TrainConfig:
        data = apply_overrides(load_yaml(path) if path is not None else {}, overrides)
        section = data.get("env") if isinstance(data.get("env"), dict) else {}
        env_id = section.get("id", ENV_ID)
        if env_id not in TRAIN_SCHEMAS:
            where = str(path) if path is not None else "--set"
            raise ConfigError(
                f"{where}: env.id {env_id!r} is not an env this project trains",
                f"choose one of {', '.join(TRAIN_SCHEMAS)}",
            )
        schema = TRAIN_SCHEMAS[env_id]
    return load_config(schema, path, overrides, check=_check_env)
