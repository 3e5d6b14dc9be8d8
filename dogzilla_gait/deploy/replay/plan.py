"""Plan a replay before any port is opened: the samples, their limits, the frames (pure).

1. :func:`plan_replay` regenerates the foot trajectory from the gait parameters with the
   project's generator (:func:`~dogzilla_gait.policies.gait.leg_frame_targets`) at the
   sample period (the thesis streams every 34 ms), wrapped in a ramp from the standing
   pose into the gait and back out: the gait's deviation from the stance is scaled by a
   smoothstep from 0 to 1 (and back), so the first and last samples are the stance. On
   the robot the stance is the one read back after the stand command
   (:func:`measured_stance`), so the first sample does not jump from where the feet are.
2. :func:`check_plan` tests every sample against LEG_LIMIT (and, when servo angles are
   streamed, the joint limits and MOTOR_LIMIT); :func:`require_safe` turns violations into
   a SafetyError before any port is opened.
3. :func:`dry_run_frames` lists what a replay sends; the real-time loop that sends it is
   :func:`dogzilla_gait.deploy.replay.loop.run_replay`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.frames import (
    DEFAULT_STANCE_MM,
    STANCE_TOLERANCE_MM,
    continuity_violations,
    feet_of_servo_deg,
    joints_of_feet_mm,
    leg_limit_text,
    leg_limit_violations,
    leg_position_frames,
    motor_angle_frames,
    motor_limit_violations,
    stand_frames,
    stop_frames,
)
from dogzilla_gait.errors import ParameterError, SafetyError
from dogzilla_gait.policies.calibration_data import UNCALIBRATED_HINT, Calibration
from dogzilla_gait.policies.gait import GaitParams, leg_frame_targets
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    LEGS,
    joint_angles_all,
    joint_limits_rad,
    joint_to_servo,
    leg_frame_to_body,
    servo_to_joint,
)

THESIS_PERIOD_S = 0.034
DEFAULT_RAMP_S = 1.0
MAX_REPLAY_S = 3600.0  # one replay plays at most an hour of gait (and of ramps)
PHASE_RAMP_IN, PHASE_GAIT, PHASE_RAMP_OUT = 0, 1, 2
COMMANDS = ("feet", "motors")


@dataclass(frozen=True)
class ReplayPlan:
    """Everything a replay will send, computed before the port is opened.

    Attributes:
        params: the gait.
        period_s: sample period, s.
        feet_mm: ``(N, 4, 3)`` foot targets, leg frame (mm), LEGS order.
        phase: ``(N,)`` 0 ramp-in, 1 gait, 2 ramp-out.
        command: ``"feet"`` (LEG_POS) or ``"motors"`` (MOTOR_ANGLE through the IK).
        servo_deg: ``(N, 4, 3)`` servo angles when ``command == "motors"``.
        reachable: ``(N, 4)`` IK reachability when ``command == "motors"``.
        calibration: the robot's geometry and servo zero (None: the assumed ones).
    """

    params: GaitParams
    period_s: float
    feet_mm: np.ndarray
    phase: np.ndarray
    command: str = "feet"
    servo_deg: Optional[np.ndarray] = None
    reachable: Optional[np.ndarray] = None
    calibration: Optional[Calibration] = None

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.feet_mm.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s."""
        return (self.n_samples - 1) * self.period_s

    def frames(self, mode: int = protocol.MODE_WRITE, per_byte: bool = False) -> List[List[bytes]]:
        """The frames of every sample (limits checked: raises SafetyError)."""
        if self.command == "motors":
            assert self.servo_deg is not None
            return [motor_angle_frames(s, mode, per_byte) for s in self.servo_deg]
        return [leg_position_frames(f, mode, per_byte) for f in self.feet_mm]


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def plan_replay(
    params: GaitParams,
    period_s: float = THESIS_PERIOD_S,
    *,
    cycles: Optional[float] = None,
    duration_s: Optional[float] = None,
    ramp_s: float = DEFAULT_RAMP_S,
    stance_mm: Sequence[float] = DEFAULT_STANCE_MM,
    command: str = "feet",
    calibration: Optional[Calibration] = None,
) -> ReplayPlan:
    """The samples of a replay: ramp-in, ``cycles`` cycles (or ``duration_s``), ramp-out.

    Args:
        params: the gait.
        period_s: sample period, s (thesis: 0.034).
        cycles: gait cycles to play (default 1 when ``duration_s`` is not given either).
        duration_s: gait time to play instead of whole cycles, s.
        ramp_s: duration of each ramp, s (0 for none).
        stance_mm: the standing foot positions (leg frame, mm; ``(3,)`` for all legs or
            ``(4, 3)`` per leg) the ramps start and end at.
        command: ``"feet"`` or ``"motors"``.
        calibration: the robot's geometry and servo zero for the IK of ``"motors"``.

    Raises:
        ParameterError: a bad period, duration, ramp or command.
    """
    if not (np.isfinite(period_s) and 0.001 <= period_s <= 1.0):
        raise ParameterError(f"period = {period_s} s is outside [0.001, 1]", "use e.g. 0.034")
    if cycles is not None and duration_s is not None:
        raise ParameterError("give either cycles or duration, not both", "drop one of them")
    if cycles is None and duration_s is None:
        cycles = 1.0
    gait_s = float(cycles) * params.period_s if cycles is not None else float(duration_s or 0)
    if not (np.isfinite(gait_s) and gait_s > 0):
        raise ParameterError(f"cycles/duration must be positive, got {gait_s} s", "e.g. 2")
    if gait_s > MAX_REPLAY_S:
        raise ParameterError(
            f"cycles/duration give {gait_s:g} s of gait, more than {MAX_REPLAY_S:g} s",
            "replay at most an hour at a time; run deploy again to go on",
        )
    if not (np.isfinite(ramp_s) and 0 <= ramp_s <= 60):
        raise ParameterError(f"ramp = {ramp_s} s is outside [0, 60] s", "e.g. 1.0")
    if command not in COMMANDS:
        raise ParameterError(f"command {command!r} is unknown", f"use one of {COMMANDS}")
    n_gait = max(1, int(round(gait_s / period_s)))
    n_ramp = int(round(ramp_s / period_s))
    k = np.arange(n_ramp + n_gait + n_ramp)
    t = (k - n_ramp) * period_s  # the gait clock starts with the gait phase
    gait_mm, _ = leg_frame_targets(params, t)
    stance = np.asarray(stance_mm, dtype=float)
    if stance.shape not in ((3,), (len(LEGS), 3)) or not np.all(np.isfinite(stance)):
        raise ParameterError(f"stance of shape {stance.shape} is invalid", "give (3,) or (4, 3) mm")
    amplitude = np.ones(k.shape)
    phase = np.full(k.shape, PHASE_GAIT)
    if n_ramp:
        up = _smoothstep(np.arange(n_ramp) / n_ramp)
        amplitude[:n_ramp] = up
        amplitude[-n_ramp:] = up[::-1]
        phase[:n_ramp] = PHASE_RAMP_IN
        phase[-n_ramp:] = PHASE_RAMP_OUT
    feet = stance + amplitude[:, None, None] * (gait_mm - stance)
    servo = reachable = None
    if command == "motors":
        g = calibration.geometry if calibration is not None else DEFAULT_GEOMETRY
        q, reachable = joint_angles_all(
            leg_frame_to_body(feet, None, g), geometry=g, return_mask=True
        )
        servo = joint_to_servo(q, calibration)
    return ReplayPlan(params, float(period_s), feet, phase, command, servo, reachable, calibration)


def measured_stance(
    servo_deg: np.ndarray,
    expected_mm: Sequence[float] = DEFAULT_STANCE_MM,
    tolerance_mm: float = STANCE_TOLERANCE_MM,
    calibration: Optional[Calibration] = None,
) -> np.ndarray:
    """The feet (leg frame, mm, ``(4, 3)``) of servo angles read back from a standing robot.

    Forward kinematics of the read angles (thesis eq. 11) through ``calibration``'s servo
    zero and geometry (default the assumed ones of
    :func:`~dogzilla_gait.policies.kinematics.servo_to_joint`).

    Raises:
        SafetyError: a foot is outside LEG_LIMIT or farther than ``tolerance_mm`` from
            ``expected_mm``: the robot is not standing the way the replay assumes.
    """
    feet = feet_of_servo_deg(servo_deg, calibration)
    off = np.linalg.norm(feet - np.asarray(expected_mm, dtype=float), axis=-1)
    bad = leg_limit_violations(feet) + [
        f"{leg.name} foot at ({x:.1f}, {y:.1f}, {z:.1f}) mm is {d:.0f} mm from the stance"
        for leg, (x, y, z), d in zip(LEGS, feet, off)
        if d > tolerance_mm
    ]
    if bad:
        fix = "put the robot on its feet on flat ground, clear its legs, and run again"
        if calibration is None:
            fix += "; " + UNCALIBRATED_HINT
        raise SafetyError(
            "the robot is not standing as expected after the stand command: " + "; ".join(bad),
            fix,
        )
    return feet


def plan_joint_angles(plan: ReplayPlan) -> np.ndarray:
    """The joint angles (rad, ``(N, 4, 3)``) the plan asks of the servos."""
    if plan.command == "motors":
        assert plan.servo_deg is not None
        return servo_to_joint(plan.servo_deg, plan.calibration)
    return joints_of_feet_mm(plan.feet_mm, plan.calibration)


def check_plan(plan: ReplayPlan, max_items: int = 5) -> List[str]:
    """Every limit the plan violates, described (empty when safe to send).

    LEG_LIMIT for every sample; for servo commands the reach, MOTOR_LIMIT and the joint
    limits; and continuity: no step between consecutive samples, ramps included, that the
    servos cannot follow in one period
    (:func:`~dogzilla_gait.deploy.wire.frames.continuity_violations`).
    """
    problems = leg_limit_violations(plan.feet_mm, max_items)
    if plan.command == "motors":
        assert plan.servo_deg is not None and plan.reachable is not None
        for sample, leg_i in np.argwhere(~plan.reachable)[:max_items]:
            problems.append(f"sample {int(sample)} {LEGS[int(leg_i)].name}: out of reach")
        problems.extend(motor_limit_violations(plan.servo_deg, max_items))
        problems.extend(_joint_limit_violations(plan, max_items))
    problems.extend(
        continuity_violations(
            plan_joint_angles(plan), plan.feet_mm, plan.period_s, max_items=max_items
        )
    )
    return problems


def _joint_limit_violations(plan: ReplayPlan, max_items: int) -> List[str]:
    assert plan.servo_deg is not None
    q = servo_to_joint(plan.servo_deg, plan.calibration)
    limits = joint_limits_rad(plan.calibration)
    lo, hi = limits[:, 0], limits[:, 1]
    bad = (q < lo - 1e-9) | (q > hi + 1e-9)
    out = []
    for sample, leg_i, joint in np.argwhere(bad)[:max_items]:
        out.append(
            f"sample {int(sample)} {LEGS[int(leg_i)].name} joint {int(joint)} = "
            f"{np.rad2deg(q[sample, leg_i, joint]):.1f} deg outside the joint limits"
        )
    return out


def require_safe(plan: ReplayPlan) -> None:
    """Raise SafetyError listing the violations if the plan breaks any limit."""
    problems = check_plan(plan)
    if problems:
        raise SafetyError(
            f"the replay would leave the limits, nothing was sent: {'; '.join(problems)}",
            f"fix the gait file (feet within LEG_LIMIT: {leg_limit_text()}; steps the servos"
            " can follow: a longer period_s, a shorter sample period or a longer ramp)",
        )


def dry_run_frames(
    plan: ReplayPlan, mode: int = protocol.MODE_WRITE, per_byte: bool = False
) -> List[Tuple[float, bytes]]:
    """(time offset s, frame) of everything a replay sends, heartbeats left out.

    The battery check and the stand before the gait, the samples at their offsets, and
    stop and stand at the end.
    """
    out: List[Tuple[float, bytes]] = [(0.0, protocol.encode_read(registers.BATTERY, 1))]
    out.extend((0.0, f) for f in stand_frames(mode))
    for k, sample in enumerate(plan.frames(mode, per_byte)):
        out.extend((k * plan.period_s, f) for f in sample)
    end = plan.duration_s
    out.extend((end, f) for f in stop_frames(mode) + stand_frames(mode))
    return out
