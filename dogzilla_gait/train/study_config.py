"""Schemas of the Optuna studies over gait parameters: ``search`` and ``pareto`` configs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Literal, Optional, Sequence, Tuple

from dogzilla_gait.envs.gait_spaces import ACTION_RANGES, check_target_speed
from dogzilla_gait.policies.gait import PARAM_RANGES, PHASE_ORDERS, SHAPES
from dogzilla_gait.train.config_base import (
    EnvSection,
    EvalConfig,
)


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
        shapes: swing shapes searched likewise (e.g. ``[rectangle, ellipse]``); empty
            means the env's ``shape`` only.
    """

    n_trials: int = 200
    study: str = "pareto"
    sampler: Literal["nsga2", "tpe"] = "nsga2"
    population_size: int = 24
    target_speed_mps: float = 0.15
    phase_orders: Tuple[str, ...] = ()
    shapes: Tuple[str, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.population_size < 2:
            raise ValueError("population_size must be at least 2")
        check_target_speed(self.target_speed_mps, "target_speed_mps")
        for key, names in (("phase_orders", PHASE_ORDERS), ("shapes", SHAPES)):
            chosen = getattr(self, key)
            if any(c not in names for c in chosen) or len(set(chosen)) != len(chosen):
                raise ValueError(f"{key} {list(chosen)} must be distinct names of {names}")


@dataclass(frozen=True)
class SearchConfig(EnvSection):
    """Everything ``search`` reads; ``seed`` seeds the samplers (speed i: seed + i)."""

    search: SearchSettings = SearchSettings()
    eval: EvalConfig = EvalConfig()


@dataclass(frozen=True)
class ParetoConfig(EnvSection):
    """Everything ``pareto`` reads; ``seed`` seeds the sampler."""

    pareto: ParetoSettings = ParetoSettings()
