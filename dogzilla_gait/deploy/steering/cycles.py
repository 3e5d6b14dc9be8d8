"""One gait cycle per command, and the checks a change of command must pass (pure).

A steered gait changes only at a cycle boundary. :class:`CycleGait` is one command's gait
(parameters and per-leg strokes), checked once: every foot inside LEG_LIMIT (the strokes'
own check) and every joint step of its cycle inside the servo-speed limit at the sample
period (:func:`~dogzilla_gait.policies.servo_speed.joint_step_excess`). A change from gait
A to gait B happens between a last sample of A at ``T_A - (dt - tau)`` and a first sample
of B at ``tau`` (``0 <= tau < dt``, the time left over when A's cycle ends between two
samples); :func:`change_problems` checks that joint step at :data:`BOUNDARY_OFFSETS`
values of ``tau``. When a direct change fails, :class:`Changes` inserts blend cycles,
commands evenly between A's and B's, up to :data:`MAX_BLENDS`, or refuses.
"""

from __future__ import annotations

from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from dogzilla_gait.deploy.wire.frames import continuity_violations, joints_of_feet_mm
from dogzilla_gait.errors import ParameterError, SafetyError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.gait import (
    GaitParams,
    LegStrokes,
    check_samples_per_cycle,
    leg_frame_targets,
)
from dogzilla_gait.policies.kinematics import DEFAULT_GEOMETRY
from dogzilla_gait.policies.servo_speed import joint_step_excess, joint_step_limit_rad
from dogzilla_gait.policies.steer import Twist

BOUNDARY_OFFSETS = 8  # values of tau per sample period at which a change is checked
MAX_BLENDS = 4  # blend cycles a change may insert before it is refused
# A change is planned only if its joint steps stay within this share of the servo limit:
# the stream meets a boundary at a phase between the checked offsets, and its own check
# (at the limit itself) must never be the one that stops the run.
CHANGE_MARGIN = 0.95
TWIST_DIGITS = 6  # commands equal to this many decimals share one checked gait


def twist_key(twist: Twist) -> Tuple[float, float, float]:
    """A command rounded for caching: equal keys walk the same gait."""
    return (
        round(twist.vx_mps, TWIST_DIGITS),
        round(twist.vy_mps, TWIST_DIGITS),
        round(twist.wz_radps, TWIST_DIGITS),
    )


def describe(twist: Twist) -> str:
    """``(vx 0.1 m/s, vy 0 m/s, wz 0.8 rad/s)``."""
    return f"(vx {twist.vx_mps:g} m/s, vy {twist.vy_mps:g} m/s, wz {twist.wz_radps:g} rad/s)"


class CycleGait:
    """One command's gait over one cycle, its own limits checked at the sample period.

    Args:
        twist: the command.
        params: the gait parameters.
        strokes: per-leg strokes (None: the parameters' own).
        sample_period_s: the stream's sample period, s.
        calibration: this robot's geometry (None: the assumed one).

    Raises:
        SafetyError: a joint of the cycle would turn further than the servos can follow
            between two samples, or a target is out of reach.
    """

    def __init__(
        self,
        twist: Twist,
        params: GaitParams,
        strokes: Optional[LegStrokes],
        sample_period_s: float,
        calibration: Optional[Calibration] = None,
    ) -> None:
        self.twist, self.params, self.strokes = twist, params, strokes
        self.period_s = params.period_s
        self.calibration = calibration
        check_samples_per_cycle(params, sample_period_s, f"the command {describe(twist)}")
        geometry = calibration.geometry if calibration is not None else DEFAULT_GEOMETRY
        excess = joint_step_excess(params, sample_period_s, geometry, strokes)
        if excess > 0:
            raise SafetyError(
                f"the command {describe(twist)} asks a joint to turn "
                f"{1 + excess:.2f} times as far per {1000 * sample_period_s:.0f} ms sample as "
                "the servos can follow, nothing was sent",
                "ask a slower command, or a table whose gait there has a longer period",
            )
        dt = float(sample_period_s)
        tau = np.arange(BOUNDARY_OFFSETS) * (dt / BOUNDARY_OFFSETS)
        # the last sample before a boundary (A's side) and the first after it (B's side)
        self.end_feet_mm = self.feet_mm(self.period_s - (dt - tau))
        self.start_feet_mm = self.feet_mm(tau)
        self.end_joints = joints_of_feet_mm(self.end_feet_mm, calibration)
        self.start_joints = joints_of_feet_mm(self.start_feet_mm, calibration)

    def feet_mm(self, t_s: np.ndarray) -> np.ndarray:
        """Foot targets at times ``t_s`` into the cycle, leg frame, mm, ``t_s.shape + (4, 3)``."""
        return leg_frame_targets(self.params, np.asarray(t_s, dtype=float), self.strokes)[0]


def change_problems(a: CycleGait, b: CycleGait, sample_period_s: float) -> List[str]:
    """Every joint step from a last sample of ``a`` to a first of ``b`` the servos cannot
    follow (at :data:`BOUNDARY_OFFSETS` offsets); empty when the change is safe."""
    step = np.abs(b.start_joints - a.end_joints)
    limit = float(joint_step_limit_rad(sample_period_s))
    bad = ~np.isfinite(step) | (step > CHANGE_MARGIN * limit + 1e-9)
    if not bad.any():
        return []
    worst = int(np.argmax(np.where(np.isfinite(step), step, np.inf).reshape(len(step), -1).max(-1)))
    joints = np.stack([a.end_joints[worst], b.start_joints[worst]])
    feet = np.stack([a.end_feet_mm[worst], b.start_feet_mm[worst]])
    over = continuity_violations(joints, feet, sample_period_s)
    if over:
        return over
    largest = float(np.degrees(np.nanmax(step[worst])))
    return [
        f"a joint turns {largest:.1f} deg across the change, within "
        f"{100 * (1 - CHANGE_MARGIN):.0f} % of the {np.degrees(limit):.1f} deg the servos follow"
        f" per {1000 * sample_period_s:.0f} ms sample"
    ]


class Changes:
    """Checked gaits by command, and how to get from one to another.

    Args:
        gait_for: ``twist -> (params, strokes)`` (raises ParameterError when the command
            cannot be walked).
        sample_period_s: the stream's sample period, s.
        calibration: this robot's geometry (None: the assumed one).
    """

    def __init__(
        self,
        gait_for: Callable[[Twist], Tuple[GaitParams, Optional[LegStrokes]]],
        sample_period_s: float,
        calibration: Optional[Calibration] = None,
    ) -> None:
        self._gait_for = gait_for
        self.sample_period_s = float(sample_period_s)
        self.calibration = calibration
        self._gaits: Dict[Tuple[float, float, float], CycleGait] = {}
        self._chains: Dict[Tuple[Tuple[float, ...], Tuple[float, ...], int], List[CycleGait]] = {}

    def gait(self, twist: Twist) -> CycleGait:
        """The checked gait of ``twist`` (built and checked once)."""
        key = twist_key(twist)
        found = self._gaits.get(key)
        if found is None:
            params, strokes = self._gait_for(twist)
            found = CycleGait(twist, params, strokes, self.sample_period_s, self.calibration)
            self._gaits[key] = found
        return found

    def chain(self, a: Twist, b: Twist, min_blends: int = 0) -> List[CycleGait]:
        """The cycles that take the stream from ``a``'s gait to ``b``'s: blends (the fewest
        that make every step safe, at least ``min_blends``), then b's.

        Raises:
            SafetyError: even :data:`MAX_BLENDS` blend cycles leave a step the servos
                cannot follow (or a blend command cannot be walked).
            ParameterError: ``a`` or ``b`` cannot be walked.
        """
        key = (twist_key(a), twist_key(b), min_blends)
        found = self._chains.get(key)
        if found is not None:
            return found
        start, end = self.gait(a), self.gait(b)
        problems: List[str] = []
        for n in range(min(min_blends, MAX_BLENDS), MAX_BLENDS + 1):
            try:
                cycles = self._blends(a, b, n) + [end]
            except (ParameterError, SafetyError) as exc:
                problems = [exc.cause]
                continue
            steps = zip([start] + cycles[:-1], cycles)
            problems = [p for x, y in steps for p in change_problems(x, y, self.sample_period_s)]
            if not problems:
                self._chains[key] = cycles
                return cycles
        raise SafetyError(
            f"the change from {describe(a)} to {describe(b)} jumps further than the servos "
            f"can follow, even with {MAX_BLENDS} blend cycles, nothing was sent: {problems[0]}",
            "put an intermediate command between them (a path segment), or a smaller change",
        )

    def _blends(self, a: Twist, b: Twist, n: int) -> List[CycleGait]:
        va, vb = a.as_array(), b.as_array()
        return [
            self.gait(Twist.from_sequence(va + (vb - va) * (i / (n + 1)))) for i in range(1, n + 1)
        ]
