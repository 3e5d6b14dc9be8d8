"""A residual policy's action on a trajectory generator: the math both the env and the robot run.

The trajectory generator (TG) is a tuned step-function gait (one gait-file row, thesis
eqs. 29-31). Every control tick the policy adds a bounded residual to each foot target
(mm, vendor leg frame: x forward, y left, z down) and may speed up or slow down the TG's
phase; the sum is clipped into the vendor's LEG_LIMIT before anything is sent.

Action layout (``action_layout``): for every leg (LEGS order) and every axis with a
non-zero bound, ``<leg>_d<axis>_mm`` in [-bound, +bound] mm; then, if the phase-rate
bound r > 0, ``phase_rate`` in [-r, r]: the phase advances by ``tick / T · (1 + rate)``.
An action component a in [-1, 1] means ``low + (a + 1) / 2 · (high - low)``, the linear
map of every exported policy (:func:`dogzilla_gait.policies.actor_net.action_to_values`).
"""

from __future__ import annotations

from typing import List, Tuple

import numpy as np

from dogzilla_gait.policies.actor_net import action_to_values
from dogzilla_gait.policies.gait import GaitParams, leg_frame_targets
from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM, LEGS

AXES: Tuple[str, ...] = ("x", "y", "z")
PHASE_RATE_FIELD = "phase_rate"
# The TG is sampled this finely per cycle and interpolated linearly between samples; the
# step function is piecewise linear in time, so only samples next to a corner err.
TABLE_SAMPLES_PER_CYCLE = 1024


def action_layout(
    residual_mm: Tuple[float, float, float], phase_rate_range: float
) -> List[Tuple[str, float, float]]:
    """``(name, low, high)`` of every action component, in order (see the module)."""
    out = []
    for leg in LEGS:
        for axis, bound in zip(AXES, residual_mm):
            if bound > 0.0:
                out.append((f"{leg.name}_d{axis}_mm", -float(bound), float(bound)))
    if phase_rate_range > 0.0:
        out.append((PHASE_RATE_FIELD, -float(phase_rate_range), float(phase_rate_range)))
    return out


class ResidualAction:
    """Turns an action in [-1, 1]^k into foot residuals (4, 3) mm and a phase-rate change.

    Args:
        residual_mm: bound of the residual on x, y, z (mm); 0 leaves the axis out.
        phase_rate_range: bound r of the phase-rate change (0: no such component).
    """

    def __init__(self, residual_mm: Tuple[float, float, float], phase_rate_range: float) -> None:
        self.layout = action_layout(residual_mm, phase_rate_range)
        self.low = np.array([f[1] for f in self.layout], dtype=float)
        self.high = np.array([f[2] for f in self.layout], dtype=float)
        axes = [i for i, b in enumerate(residual_mm) if b > 0.0]
        # Flat indices into a (4, 3) residual array, in action order.
        self._slots = np.array([3 * leg.index + a for leg in LEGS for a in axes], dtype=int)
        self.has_phase_rate = phase_rate_range > 0.0

    @property
    def size(self) -> int:
        """Number of action components."""
        return len(self.layout)

    @property
    def names(self) -> Tuple[str, ...]:
        """Names of the action components."""
        return tuple(f[0] for f in self.layout)

    def split(self, action: np.ndarray) -> Tuple[np.ndarray, float]:
        """``(residual (4, 3) mm, phase-rate change)`` of one action (clipped into the box)."""
        values = action_to_values(np.asarray(action, dtype=float).reshape(-1), self.low, self.high)
        residual = np.zeros(12)
        residual[self._slots] = values[: len(self._slots)]
        rate = float(values[-1]) if self.has_phase_rate else 0.0
        return residual.reshape(4, 3), rate


def trajectory_table(params: GaitParams, samples: int = TABLE_SAMPLES_PER_CYCLE) -> np.ndarray:
    """The TG's foot targets at phases 0, 1/n, ..., 1 of one cycle, ``(n + 1, 4, 3)`` mm."""
    phases = np.arange(samples + 1) / samples
    feet, _ = leg_frame_targets(params, phases * params.period_s)
    return feet


def table_feet(table: np.ndarray, phase: float) -> np.ndarray:
    """The TG's foot targets at ``phase`` (cycles; its fraction counts), ``(4, 3)`` mm."""
    n = len(table) - 1
    x = (phase % 1.0) * n
    i = min(int(x), n - 1)
    w = x - i
    return table[i] * (1.0 - w) + table[i + 1] * w


def residual_feet(tg_mm: np.ndarray, residual_mm: np.ndarray) -> np.ndarray:
    """TG targets plus residuals, clipped into LEG_LIMIT (vendor leg frame, mm)."""
    feet = np.asarray(tg_mm, dtype=float) + residual_mm
    return np.minimum(np.maximum(feet, LEG_LIMIT_MM[:, 0]), LEG_LIMIT_MM[:, 1])


def advance_phase(phase: float, tick_s: float, period_s: float, rate: float) -> float:
    """The TG phase one tick later (cycles): ``phase + tick / T · (1 + rate)``."""
    return phase + tick_s / period_s * (1.0 + rate)
