"""The samples of a steered gait, cycle by cycle (pure).

:class:`SteeredStream` yields one foot target per sample period: a ramp in from the stance
to the first cycle's gait, the gait (a new cycle's gait asked of ``next_cycle`` at every
boundary, the time left over carried into it), and a ramp out to the stance once
``next_cycle`` says the last cycle has ended. Every change is checked again as it is made
(:func:`~.cycles.change_problems`; SafetyError, so nothing of it is sent).
:func:`require_ramps` checks the ramps in and out of gaits a run may start or end on.
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.replay.plan import (
    PHASE_GAIT,
    PHASE_RAMP_IN,
    PHASE_RAMP_OUT,
    ReplayPlan,
    require_safe,
)
from dogzilla_gait.deploy.steering.cycles import CycleGait, change_problems, describe
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies.calibration_data import Calibration

BOUNDARY_TOL_S = 1e-9


def _smoothstep(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


class SteeredStream:
    """One foot target per call: ramp in, cycles chosen one at a time, ramp out.

    Args:
        first: the gait of the ramp in and the first cycle.
        next_cycle: asked at each boundary of the gait for the next cycle's gait, with
            the cycle that ended; None: that was the last, ramp out.
        sample_period_s: s.
        n_ramp: samples of each ramp.
        stance_mm: where the ramps start and end, ``(3,)`` or ``(4, 3)`` mm.
    """

    def __init__(
        self,
        first: CycleGait,
        next_cycle: Callable[[CycleGait], Optional[CycleGait]],
        sample_period_s: float,
        n_ramp: int,
        stance_mm: Sequence[float],
    ) -> None:
        self.gait = first
        self.next_cycle = next_cycle
        self.dt = float(sample_period_s)
        self.n_ramp = int(n_ramp)
        self.stance = np.asarray(stance_mm, dtype=float)
        self.k = 0
        self.phase = PHASE_RAMP_IN if self.n_ramp else PHASE_GAIT
        self.out_k = 0  # samples of the ramp out so far
        self.t_in = (-self.n_ramp * self.dt) % first.period_s  # the gait starts at t = 0
        self.gait_samples = 0

    def next_sample(self) -> Optional[Tuple[np.ndarray, int]]:
        """The next target (leg frame, mm, ``(4, 3)``) and its phase; None after the end."""
        if self.phase == PHASE_RAMP_OUT and self.out_k >= self.n_ramp:
            return None
        if self.phase == PHASE_RAMP_IN:
            amplitude = _smoothstep(self.k / self.n_ramp)
        elif self.phase == PHASE_RAMP_OUT:
            amplitude = _smoothstep(1.0 - (self.out_k + 1) / self.n_ramp)
            self.out_k += 1
        else:
            amplitude = 1.0
            self.gait_samples += 1
        phase = self.phase
        feet = self.stance + amplitude * (self.gait.feet_mm(np.array(self.t_in)) - self.stance)
        self._advance()
        return feet, phase

    def _advance(self) -> None:
        self.k += 1
        if self.phase == PHASE_RAMP_IN and self.k >= self.n_ramp:
            self.phase = PHASE_GAIT
        self.t_in += self.dt
        if self.t_in < self.gait.period_s - BOUNDARY_TOL_S:
            return
        self.t_in -= self.gait.period_s
        if self.phase != PHASE_GAIT or self.gait_samples == 0:
            return  # the ramps keep their gait; the gait phase begins on a boundary
        new = self.next_cycle(self.gait)
        if new is None:
            self.phase = PHASE_RAMP_OUT
            return
        problems = change_problems(self.gait, new, self.dt)
        if problems:
            raise SafetyError(
                f"the change from {describe(self.gait.twist)} to {describe(new.twist)} jumps "
                f"further than the servos can follow, not sent: {problems[0]}",
                "run again with --no-heading-hold, or report this: the change was checked",
            )
        self.gait = new

    def drain(self) -> Tuple[np.ndarray, np.ndarray]:
        """Every remaining sample: feet ``(N, 4, 3)`` mm and phases ``(N,)``."""
        feet, phases = [], []
        while True:
            sample = self.next_sample()
            if sample is None:
                break
            feet.append(sample[0])
            phases.append(sample[1])
        return np.asarray(feet), np.asarray(phases)


def require_ramps(
    gaits: Sequence[CycleGait],
    sample_period_s: float,
    n_ramp: int,
    stance_mm: Sequence[float],
    calibration: Optional[Calibration] = None,
) -> None:
    """The ramp in to and out of each of ``gaits`` from ``stance_mm``, checked as a replay
    (a run may end on any of them: a heading correction, a drive command).

    Raises:
        SafetyError: a ramp the servos cannot follow or a foot outside LEG_LIMIT.
    """
    for gait in gaits:
        stream = SteeredStream(gait, lambda ended: None, sample_period_s, n_ramp, stance_mm)
        feet, phase = stream.drain()
        plan = ReplayPlan(
            gait.params, sample_period_s, feet, phase, "feet", None, None, calibration
        )
        require_safe(plan)
