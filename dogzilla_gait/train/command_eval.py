"""One evaluator for every command controller: held-out commands in held-out worlds.

``bench commands`` scores a steering table and a command policy with the same function,
:func:`score_controller`, in ``DogzillaCommand-v0``: the table through
:class:`TableController` (its row for a command as that env's action, held every half
cycle), the policy through :class:`PolicyController` (the numpy actor on what the wire
reads). Each episode holds one command drawn from the box (:func:`held_out_commands`) in
one world of a kind (:mod:`~dogzilla_gait.envs.worlds`, seeds no training draws).

An episode's tracking error is taken per gait cycle (two half cycles, so the trot's sway
within a cycle cancels), after the first cycle out of standing: the mean over cycles of
|command - walked| per axis, and ``tracking``, the mean of the three each over its
half-range of the box (so no axis dominates). A fall ends the episode; every cycle it
cuts off counts as walking nothing. A command the table refuses (outside it, or in a cell
with an unreachable corner) is not walked: its error is the command itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Protocol, Sequence, Tuple

import numpy as np

from dogzilla_gait.envs import worlds
from dogzilla_gait.envs.command_env import DogzillaCommandEnv
from dogzilla_gait.errors import ParameterError
from dogzilla_gait.policies import command_gait
from dogzilla_gait.policies.command_table import CommandTable
from dogzilla_gait.policies.steer import Twist

# The cycles out of standing that are not scored (the first gait cycle).
WARMUP_HALF_CYCLES = 2
# Seed of the held-out commands' draw: above every training and held-out world seed.
COMMAND_SEED = worlds.HELD_OUT_SEED_BASE + len(worlds.WORLD_KINDS) * worlds.SEEDS_PER_KIND
METRICS: Tuple[str, ...] = (
    "tracking",
    "vx_error_mps",
    "vy_error_mps",
    "wz_error_radps",
    "fell",
    "tilt_max_deg",
    "heading_drift_deg",
)


class Controller(Protocol):
    """What the evaluator drives: told the command, then asked an action each half cycle."""

    def start(self, command: Twist) -> bool:
        """Take an episode's command; False if it refuses to walk it."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action of the next half cycle."""


def table_action(table: CommandTable, command: Twist) -> np.ndarray:
    """The command env's action that walks ``table``'s gait for ``command``.

    The table's per-leg strokes (:meth:`CommandTable.gait_for`, interpolated as deploy
    does) less the command's nominal strokes is the correction; its step height is the
    action's ``zm_mm``; both clipped into the action's bounds.

    Raises:
        ParameterError: the table refuses the command, or its timing is not the command
            gait's (period 0.3 s, duty factor 0.6).
    """
    params, strokes = table.gait_for(command)
    if not (
        np.isclose(params.period_s, command_gait.PERIOD_S)
        and np.isclose(params.beta, command_gait.BETA)
    ):
        raise ParameterError(
            f"the table's gait (T {params.period_s:g} s, beta {params.beta:g}) is not the "
            f"command gait's (T {command_gait.PERIOD_S:g} s, beta {command_gait.BETA:g})",
            "search the table with configs/steer.yaml's timing",
        )
    walked = np.stack([strokes.xg_mm - strokes.xs_mm, strokes.yg_mm - strokes.ys_mm], axis=1)
    correction = walked - command_gait.nominal_strokes_mm(command)
    values = np.concatenate([correction[:, 0], correction[:, 1], [params.zm_mm]])
    low, high = command_gait.ACTION_LOW, command_gait.ACTION_HIGH
    return np.clip(2.0 * (values - low) / (high - low) - 1.0, -1.0, 1.0).astype(np.float32)


class TableController:
    """A steering table held open loop: the same action every half cycle of a command."""

    def __init__(self, table: CommandTable) -> None:
        self.table = table
        self._action: Optional[np.ndarray] = None

    def start(self, command: Twist) -> bool:
        try:
            self._action = table_action(self.table, command)
        except ParameterError:
            self._action = None
        return self._action is not None

    def act(self, obs: np.ndarray) -> np.ndarray:
        assert self._action is not None
        return self._action


class PolicyController:
    """A command policy: its numpy actor (anything with ``act(obs)``) each half cycle."""

    def __init__(self, actor: Any) -> None:
        self.actor = actor

    def start(self, command: Twist) -> bool:
        return True

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.actor.act(obs), dtype=np.float32)


@dataclass(frozen=True)
class HeldOut:
    """What every controller is scored on.

    Attributes:
        commands: the held-out commands, (vx, vy, wz) each.
        worlds: names of world kinds (:data:`~dogzilla_gait.envs.worlds.WORLD_KINDS`).
        half_cycles: episode length in half cycles.
    """

    commands: Tuple[Tuple[float, float, float], ...]
    worlds: Tuple[str, ...]
    half_cycles: int


def held_out_commands(
    box: Sequence[Tuple[float, float]], count: int, seed: int = COMMAND_SEED
) -> Tuple[Tuple[float, float, float], ...]:
    """``count`` commands drawn uniformly from ``box`` ((low, high) of vx, vy, wz)."""
    rng = np.random.default_rng(seed)
    low, high = np.array(box, dtype=float).T
    return tuple(tuple(float(v) for v in rng.uniform(low, high)) for _ in range(count))


def score_controller(controller: Controller, held_out: HeldOut) -> Dict[str, List[Dict[str, Any]]]:
    """Every episode's numbers (:data:`METRICS`, ``refused``) by world kind."""
    scored: Dict[str, List[Dict[str, Any]]] = {}
    for name in held_out.worlds:
        env = DogzillaCommandEnv(max_half_cycles=held_out.half_cycles, **_world(name))
        seeds = worlds.held_out_seeds(name, len(held_out.commands))
        try:
            scored[name] = [
                run_episode(env, controller, Twist(*command), seed)
                for command, seed in zip(held_out.commands, seeds)
            ]
        finally:
            env.close()
    return scored


def _world(name: str) -> Dict[str, Any]:
    kwargs = worlds.world_kind(name).env_kwargs()
    return {k: v for k, v in kwargs.items() if v is not None}


def run_episode(
    env: DogzillaCommandEnv, controller: Controller, command: Twist, seed: int
) -> Dict[str, Any]:
    """One held-out episode of ``controller`` on ``command`` (see the module)."""
    half_ranges = np.array(env.half_ranges)
    target = command.as_array()
    cycles = (env.max_half_cycles - WARMUP_HALF_CYCLES) // 2
    if not controller.start(command):
        return _episode(np.tile(np.abs(target), (cycles, 1)), half_ranges, False, 0.0, 0.0, True)
    obs, _ = env.reset(seed=seed, options={"command": target.tolist()})
    walked: List[np.ndarray] = []
    tilt, drift, fell = 0.0, 0.0, False
    for k in range(env.max_half_cycles):
        obs, _, terminated, truncated, info = env.step(controller.act(obs))
        tilt = max(tilt, float(info.get("tilt_max_deg", 0.0)))
        if terminated:
            fell = True
            break
        drift = float(info["heading_error_deg"])
        if k >= WARMUP_HALF_CYCLES:
            walked.append(np.array([info["vx_mps"], info["vy_mps"], info["wz_radps"]]))
        if truncated:
            break
    pairs = len(walked) // 2
    per_cycle = np.array(walked[: 2 * pairs]).reshape(pairs, 2, 3).mean(axis=1)
    errors = np.abs(target - per_cycle) if pairs else np.zeros((0, 3))
    missed = np.tile(np.abs(target), (cycles - pairs, 1))  # cut off by a fall
    return _episode(np.vstack([errors, missed]), half_ranges, fell, tilt, abs(drift), False)


def _episode(
    errors: np.ndarray,
    half_ranges: np.ndarray,
    fell: bool,
    tilt_deg: float,
    drift_deg: float,
    refused: bool,
) -> Dict[str, Any]:
    mean = errors.mean(axis=0) if len(errors) else np.zeros(3)
    return {
        "tracking": float(np.mean(mean / half_ranges)),
        "vx_error_mps": float(mean[0]),
        "vy_error_mps": float(mean[1]),
        "wz_error_radps": float(mean[2]),
        "fell": bool(fell),
        "tilt_max_deg": float(tilt_deg),
        "heading_drift_deg": float(drift_deg),
        "refused": bool(refused),
    }


def world_means(episodes: Sequence[Dict[str, Any]]) -> Dict[str, float]:
    """One seed's numbers in one world: the episodes' means, falls and refusals counted."""
    means = {m: float(np.mean([e[m] for e in episodes])) for m in METRICS if m != "fell"}
    means["falls"] = float(sum(e["fell"] for e in episodes))
    means["refused"] = float(sum(e["refused"] for e in episodes))
    return means
