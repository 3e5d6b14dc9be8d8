"""Schemas of the ``train`` and ``search`` configs: frozen, validated dataclasses.

The ``env:`` section of both is checked against :class:`DogzillaGaitEnv`'s keyword
arguments (``EnvConfig`` is generated from that signature, so the env's tunables are
written down once). The ``ppo:`` section uses the keys of rl-baselines3-zoo's
hyperparameter files. Strings are never ``eval``-ed: a linear schedule is written
``lin_3e-4``, an activation function by name.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, Literal, Optional, Sequence, Tuple, Union

from dogzilla_gait.config import apply_overrides, load_config, load_yaml, schema_fields
from dogzilla_gait.envs import ENV_ID, RESIDUAL_ENV_ID
from dogzilla_gait.envs.gait_env import ACTION_RANGES, DogzillaGaitEnv, check_target_speed
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.gait import PARAM_RANGES, PHASE_ORDERS

# The envs a train config can name in ``env.id`` (DogzillaGait-v1 when it names none).
ENV_CLASSES: Dict[str, type] = {ENV_ID: DogzillaGaitEnv, RESIDUAL_ENV_ID: DogzillaResidualEnv}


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


def _env_kwargs(env: Any) -> Dict[str, Any]:
    kwargs = dataclasses.asdict(env)
    kwargs.pop("id")
    return kwargs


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
    vec_env: Literal["subproc", "dummy"] = "subproc"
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


def check_ranges(ranges: Optional[Dict[str, Tuple[float, float]]]) -> None:
    """Named search ranges ``{field: [low, high]}`` lie inside the gait's parameter limits.

    Raises:
        ValueError: an unknown field, or bounds that are not an increasing pair inside them.
    """
    for name, bounds in (ranges or {}).items():
        if name not in PARAM_RANGES:
            raise ValueError(f"ranges: unknown field {name!r} (allowed: {', '.join(PARAM_RANGES)})")
        lo, hi, _ = PARAM_RANGES[name]
        if (
            not isinstance(bounds, (list, tuple))
            or len(bounds) != 2
            or not all(isinstance(b, (int, float)) and math.isfinite(b) for b in bounds)
            or not lo <= bounds[0] < bounds[1] <= hi
        ):
            raise ValueError(f"ranges.{name} = {bounds!r} must be [low, high] inside [{lo}, {hi}]")


def search_space(
    ranges: Optional[Dict[str, Tuple[float, float]]], action_fields: Sequence[str]
) -> Dict[str, Tuple[float, float]]:
    """The search box ``{field: (low, high)}`` in physical units: ``ranges``, or else the
    env's action box (its ``action_fields`` and their ranges)."""
    if ranges:
        return {k: (float(v[0]), float(v[1])) for k, v in ranges.items()}
    return {name: ACTION_RANGES[name] for name in action_fields}


@dataclass(frozen=True)
class StudySettings:
    """What every Optuna study over gait parameters reads (``search`` and ``pareto``).

    Attributes:
        n_trials: completed trials of a study; with several workers on one storage, they
            stop together when the study has this many.
        cycles: cycles of a trial's rollout; its statistics leave out the first
            ``warmup_cycles``.
        warmup_cycles: first cycles of a trial left out of the objective.
        episode_seed: seed of the episode every trial is scored on.
        ranges: named ranges ``{field: [low, high]}`` to search (physical units); empty
            means the env's action box (its ``action_fields`` and their ranges).
        study: study name (``search``: its prefix, each study is ``<study>-v<speed>``).
        heartbeat_interval_s: Optuna heartbeat, so a killed worker's trial is failed.
        grace_period_s: seconds without heartbeat before a trial is failed (None: 2x).
        max_retry: how often a trial failed by a dead worker is re-queued.
    """

    n_trials: int = 60
    cycles: int = 4
    warmup_cycles: int = 1
    episode_seed: int = 0
    ranges: Optional[Dict[str, Tuple[float, float]]] = None
    study: str = "search"
    heartbeat_interval_s: int = 60
    grace_period_s: Optional[int] = None
    max_retry: int = 3

    def __post_init__(self) -> None:
        if self.n_trials < 1:
            raise ValueError("n_trials must be at least 1")
        if not 0 <= self.warmup_cycles < self.cycles:
            raise ValueError("warmup_cycles must be in [0, cycles)")
        check_ranges(self.ranges)

    def space(self, action_fields: Sequence[str]) -> Dict[str, Tuple[float, float]]:
        """The search box ``{field: (low, high)}`` in physical units."""
        return search_space(self.ranges, action_fields)


@dataclass(frozen=True)
class SearchSettings(StudySettings):
    """Direct search over gait parameters with Optuna (one study per target speed).

    Attributes (beside :class:`StudySettings`'):
        sampler: ``cmaes`` (default), ``tpe`` or ``random``.
        vary_episode_seed: score trial ``n`` on seed ``episode_seed + n`` instead, so in a
            randomised env (``env.randomize``) every trial meets another world and the
            search cannot tune to one draw.
        realism: ``reject`` scores a gait that fails the realism gate (speed above
            ``env.realism_speed_factor`` x kinematic, foot slip above
            ``env.realism_slip_mm``, a MuJoCo warning) like a fall; ``off`` (default)
            leaves the objective alone. To penalise instead, set ``env.realism_weight``.

    The objective is the mean reward of the cycles after ``warmup_cycles``; a fall costs
    as in the env's reward (its cycle and every scored cycle it cut off at the worst cycle
    cost, plus ``fall_penalty``).
    """

    sampler: Literal["cmaes", "tpe", "random"] = "cmaes"
    vary_episode_seed: bool = False
    realism: Literal["off", "reject"] = "off"


@dataclass(frozen=True)
class ParetoSettings(StudySettings):
    """A multi-objective Optuna study: speed, cost of transport, minimum stability margin.

    Attributes (beside :class:`StudySettings`', whose ``n_trials`` counts the gaits that
    stayed up and passed the realism gate, and whose minimum margin covers every cycle):
        sampler: ``nsga2`` (Optuna's NSGAIISampler, default) or ``tpe`` (its TPESampler,
            multi-objective).
        population_size: individuals per NSGA-II generation.
        target_speed_mps: V_ref of the rollouts; it changes only the reported speed error.
        phase_orders: phase orders searched as a categorical parameter (e.g. ``[walk,
            trot]``); empty means the env's ``phase_order`` only.
    """

    n_trials: int = 200
    study: str = "pareto"
    sampler: Literal["nsga2", "tpe"] = "nsga2"
    population_size: int = 24
    target_speed_mps: float = 0.15
    phase_orders: Tuple[str, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.population_size < 2:
            raise ValueError("population_size must be at least 2")
        check_target_speed(self.target_speed_mps, "target_speed_mps")
        unknown = [p for p in self.phase_orders if p not in PHASE_ORDERS]
        if unknown or len(set(self.phase_orders)) != len(self.phase_orders):
            raise ValueError(
                f"phase_orders {list(self.phase_orders)} must be distinct names of {PHASE_ORDERS}"
            )


@dataclass(frozen=True)
class _EnvSection:
    """A config with a ``seed`` and an ``env`` section (the env's keyword arguments)."""

    seed: int = 0
    env: EnvConfig = EnvConfig()  # type: ignore[valid-type]

    def env_kwargs(self) -> Dict[str, Any]:
        """The env's keyword arguments (a fresh dict, without ``id``)."""
        return _env_kwargs(self.env)


@dataclass(frozen=True)
class SearchConfig(_EnvSection):
    """Everything ``search`` reads; ``seed`` seeds the samplers (speed i: seed + i)."""

    search: SearchSettings = SearchSettings()
    eval: EvalConfig = EvalConfig()


@dataclass(frozen=True)
class ParetoConfig(_EnvSection):
    """Everything ``pareto`` reads; ``seed`` seeds the sampler."""

    pareto: ParetoSettings = ParetoSettings()


def _check_env(config: Any, where: str) -> None:
    """The env itself accepts the config's env arguments (it checks more than their types)."""
    try:
        env_class(config.env.id)(**config.env_kwargs()).close()
    except ConfigError as exc:
        raise ConfigError(f"{where}: env: {exc.cause}", exc.fix) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: env: {exc}", "fix the env section") from None


TRAIN_SCHEMAS: Dict[str, type] = {ENV_ID: TrainConfig, RESIDUAL_ENV_ID: ResidualTrainConfig}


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
