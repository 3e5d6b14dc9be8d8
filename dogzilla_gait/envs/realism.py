"""The realism gate: a simulated walk the real robot could repeat, or an artefact.

An optimiser that is scored on speed alone finds speed where the simulation is least like
the robot: feet that slide instead of stepping, a body carried faster than the feet
push it, a solver that has stopped being accurate (MuJoCo warnings). The gate measures how
far a gait is past each of three limits, from the evaluator's metrics
(:data:`dogzilla_gait.envs.metrics.METRIC_KEYS`) or from one env cycle:

- ``speed_excess``: measured speed above ``speed_factor`` x the kinematic speed (the
  speed the feet command, thesis eqs. 13 and 22): the body moves faster than the gait.
- ``foot_slip``: feet sliding at their contact points more than ``slip_mm`` per stance (each foot
  stands once per cycle, so the evaluator's per-cycle mean per foot is per stance).
- ``mujoco_warning``: the rollout raised a MuJoCo warning or went non-finite.

A steered gait (:mod:`dogzilla_gait.policies.steer`) is held to the same gates on its
planar speed (the magnitude of (vx, vy) against the strokes' own twist) and to one more,
``yaw_excess`` (:data:`TWIST_GATES`): a yaw rate above ``speed_factor`` x the kinematic
yaw rate is a turn bought by sliding the feet, not by stepping them round. Its limit is at
least :data:`YAW_DRIFT_ALLOWANCE_RADPS`: a gait whose feet do not turn it still drifts a
little, which the tracking term charges and heading hold corrects; the gate is for turns.

Excesses are dimensionless (0 inside the limit, 1 = twice the limit), so one weight can
turn them into a reward term, and a search can reject any gait with a non-zero one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Iterable, Mapping, Sequence, Tuple

import numpy as np

from dogzilla_gait.envs import metrics as metric_names
from dogzilla_gait.errors import ConfigError

GATES: Tuple[str, ...] = ("speed_excess", "foot_slip", "mujoco_warning")
# The metric keys the gate reads (evaluator metrics and env info use the same names).
SPEED_KEY = metric_names.MEAN_SPEED
KINEMATIC_KEY = metric_names.KINEMATIC_SPEED
SLIP_KEY = metric_names.CONTACT_SLIP
REASONS_KEY = "termination_reasons"
# Termination reasons (env info) that mean the physics could not be trusted.
UNTRUSTED_PREFIXES: Tuple[str, ...] = ("mujoco_warning", "nan_state")
# Below this the speed limit is measured against this speed instead of the kinematic
# one, so a gait stepping in place is not "infinitely" too fast at 1 mm/s, m/s.
MIN_SPEED_SCALE_MPS = 0.01
# A steered gait's gates: the straight ones plus the yaw rate (module doc).
TWIST_GATES: Tuple[str, ...] = ("speed_excess", "yaw_excess", "foot_slip", "mujoco_warning")
YAW_KEY = "mean_yaw_rate_radps"  # measured yaw rate per cycle (body, about z)
KINEMATIC_YAW_KEY = "kinematic_yaw_rate_radps"  # the yaw rate the strokes command
# The yaw gate's limit is never below this (module doc): about 6 deg/s, a drift heading
# hold takes out within a cycle or two of the table's room, rad/s.
YAW_DRIFT_ALLOWANCE_RADPS = 0.1


@dataclass(frozen=True)
class RealismLimits:
    """The three limits of the gate.

    Attributes:
        speed_factor: measured speed may be at most this times the kinematic speed.
        slip_mm: mean foot slide per stance while in contact, mm.
    """

    speed_factor: float = 1.1
    slip_mm: float = 5.0

    def __post_init__(self) -> None:
        for name in ("speed_factor", "slip_mm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(
                    f"realism limit {name} = {value!r} must be a positive number",
                    "use e.g. realism_speed_factor 1.1 and realism_slip_mm 5",
                )


def speed_excess(
    speed_mps, kinematic_speed_mps, speed_factor: float, min_scale: float = MIN_SPEED_SCALE_MPS
):
    """How far the measured speed is above ``speed_factor`` x the kinematic speed, / limit.

    Vectorised; 0 inside the limit. Speeds are compared in magnitude (a gait walks one way).
    A limit below ``min_scale`` is measured against ``min_scale``.
    """
    limit = speed_factor * np.abs(np.asarray(kinematic_speed_mps, dtype=float))
    over = np.abs(np.asarray(speed_mps, dtype=float)) - limit
    return np.maximum(over, 0.0) / np.maximum(limit, min_scale)


def yaw_excess(yaw_rate_radps, kinematic_yaw_rate_radps, speed_factor: float):
    """How far the yaw rate is above its limit, / limit (0 inside; vectorised): the limit is
    ``speed_factor`` x the kinematic yaw rate, at least :data:`YAW_DRIFT_ALLOWANCE_RADPS`."""
    limit = np.maximum(
        speed_factor * np.abs(np.asarray(kinematic_yaw_rate_radps, dtype=float)),
        YAW_DRIFT_ALLOWANCE_RADPS,
    )
    return np.maximum(np.abs(np.asarray(yaw_rate_radps, dtype=float)) - limit, 0.0) / limit


def slip_excess(slip_mm, limit_mm: float):
    """How far the foot slip per stance is above ``limit_mm``, / limit (0 inside)."""
    return np.maximum(np.asarray(slip_mm, dtype=float) / limit_mm - 1.0, 0.0)


def untrusted(reasons: Iterable[str]) -> bool:
    """True if any termination reason is a MuJoCo warning or a non-finite state."""
    return any(str(r).startswith(UNTRUSTED_PREFIXES) for r in reasons)


def excesses(
    metrics: Mapping[str, Any], limits: RealismLimits = RealismLimits()
) -> Dict[str, float]:
    """Every gate's excess for one set of metrics (evaluator keys, see module doc).

    A missing slip (no cycle measured) counts as none; a missing kinematic speed as 0.
    """
    kinematic = metrics.get(KINEMATIC_KEY) or 0.0
    slip = metrics.get(SLIP_KEY) or 0.0
    return {
        "speed_excess": float(
            speed_excess(metrics.get(SPEED_KEY) or 0.0, kinematic, limits.speed_factor)
        ),
        "foot_slip": float(slip_excess(slip, limits.slip_mm)),
        "mujoco_warning": float(untrusted(metrics.get(REASONS_KEY) or ())),
    }


def twist_excesses(
    metrics: Mapping[str, Any], limits: RealismLimits = RealismLimits()
) -> Dict[str, float]:
    """Every gate's excess for a steered gait (:data:`TWIST_GATES`).

    ``metrics`` holds the planar speeds under the straight keys (``SPEED_KEY``: |(vx, vy)|
    walked, ``KINEMATIC_KEY``: |(vx, vy)| of the strokes' twist, m/s) and the yaw rates
    under :data:`YAW_KEY` and :data:`KINEMATIC_YAW_KEY` (rad/s).
    """
    over = excesses(metrics, limits)
    over["yaw_excess"] = float(
        yaw_excess(
            metrics.get(YAW_KEY) or 0.0, metrics.get(KINEMATIC_YAW_KEY) or 0.0, limits.speed_factor
        )
    )
    return {gate: over[gate] for gate in TWIST_GATES}


def twist_violations(
    metrics: Mapping[str, Any], limits: RealismLimits = RealismLimits()
) -> Tuple[str, ...]:
    """The gates a steered gait fails (in :data:`TWIST_GATES` order); empty if realistic."""
    over = twist_excesses(metrics, limits)
    return tuple(gate for gate in TWIST_GATES if over[gate] > 0.0)


def violations(
    metrics: Mapping[str, Any], limits: RealismLimits = RealismLimits()
) -> Tuple[str, ...]:
    """The gates a gait fails (in :data:`GATES` order); empty when it is realistic."""
    over = excesses(metrics, limits)
    return tuple(gate for gate in GATES if over[gate] > 0.0)


def cost(metrics: Mapping[str, Any], limits: RealismLimits = RealismLimits()) -> float:
    """Sum of the excesses: the realism cost one weight turns into a reward term."""
    return float(sum(excesses(metrics, limits).values()))


def describe(metrics: Mapping[str, Any], limits: RealismLimits = RealismLimits()) -> str:
    """One line naming the failed gates with their numbers ("" when none failed)."""
    parts = []
    for gate in violations(metrics, limits):
        if gate == "speed_excess":
            parts.append(
                f"speed {metrics.get(SPEED_KEY, 0.0):.3f} m/s > {limits.speed_factor:g} x "
                f"kinematic {metrics.get(KINEMATIC_KEY, 0.0):.3f} m/s"
            )
        elif gate == "foot_slip":
            parts.append(f"foot slip {metrics.get(SLIP_KEY, 0.0):.1f} mm > {limits.slip_mm:g} mm")
        else:
            parts.append("MuJoCo warning")
    return "; ".join(parts)


def cycle_metrics(infos: Sequence[Mapping[str, Any]]) -> Dict[str, Any]:
    """The gate's metrics from env ``info`` dicts of several cycles (means over cycles).

    Cycles that ended unstable carry no measurements; their reason is kept.
    """
    measured = [i for i in infos if "speed_mps" in i]
    reasons = [str(i["termination_reason"]) for i in infos if "termination_reason" in i]

    def mean(key: str) -> float:
        return float(np.mean([i[key] for i in measured])) if measured else 0.0

    return {
        SPEED_KEY: mean("speed_mps"),
        KINEMATIC_KEY: mean("kinematic_speed_mps"),
        SLIP_KEY: mean("contact_slip_mm"),
        REASONS_KEY: sorted(set(reasons)),
    }
