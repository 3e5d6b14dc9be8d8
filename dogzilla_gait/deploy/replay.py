"""Replay a gait on the robot: plan, check, then stream foot targets on a fixed schedule.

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
3. :func:`run_replay` sends sample k at the absolute deadline ``t0 + k * period`` on the
   monotonic clock (never ``sleep(period)``, so errors do not accumulate), and between
   samples keeps a heartbeat: it reads the battery every third of a period. When the
   robot has sent nothing for one period, has sent only garbage for half a second, or the
   port fails, the replay stops at once, and its last frames are stop and stand (when the
   link still takes writes). The report gives the timing jitter (p50/p99/max period
   error).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy import protocol as P
from dogzilla_gait.deploy.driver import (
    Dogzilla,
    leg_limit_violations,
    leg_position_frames,
    motor_angle_frames,
    motor_limit_violations,
    stand_frames,
    stop_frames,
)
from dogzilla_gait.errors import LinkError, ParameterError, SafetyError
from dogzilla_gait.policies.calibration import UNCALIBRATED_HINT, Calibration
from dogzilla_gait.policies.gait import GaitParams, leg_frame_targets
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    DEFAULT_STANCE_Z_MM,
    LEGS,
    body_to_leg_frame,
    foot_positions,
    joint_angles_all,
    joint_limits_rad,
    joint_to_servo,
    leg_frame_to_body,
    servo_to_joint,
)

THESIS_PERIOD_S = 0.034
DEFAULT_RAMP_S = 1.0
MAX_REPLAY_S = 3600.0  # one replay plays at most an hour of gait (and of ramps)
DEFAULT_STANCE_MM = (0.0, 0.0, DEFAULT_STANCE_Z_MM)
# A foot read back farther than this from DEFAULT_STANCE_MM after the stand command means
# the robot is not standing as expected (lying, held, a leg blocked): the replay refuses.
# The vendor's reset pose itself stands the feet 9.4 mm behind and 1.4 mm below it.
STANCE_TOLERANCE_MM = 25.0
PHASE_RAMP_IN, PHASE_GAIT, PHASE_RAMP_OUT = 0, 1, 2
PHASE_NAMES = ("ramp-in", "gait", "ramp-out")
COMMANDS = ("feet", "motors")
HEARTBEAT_FRACTION = 1.0 / 3.0  # heartbeat every third of a period
SEND_MARGIN_S = 0.002  # a heartbeat ends this long before the next deadline
CONFIRM_S = 0.005  # the last read before declaring a silent robot
GARBLED_TIMEOUT_S = 0.5  # longest time without a valid reply (the vendor's read timeout)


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

    def frames(self, mode: int = P.MODE_WRITE, per_byte: bool = False) -> List[List[bytes]]:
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
    g = calibration.geometry if calibration is not None else DEFAULT_GEOMETRY
    q = servo_to_joint(np.asarray(servo_deg, dtype=float), calibration)
    feet = body_to_leg_frame(foot_positions(q, g), None, g)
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


def check_plan(plan: ReplayPlan, max_items: int = 5) -> List[str]:
    """Every limit the plan violates, described (empty when safe to send)."""
    problems = leg_limit_violations(plan.feet_mm, max_items)
    if plan.command == "motors":
        assert plan.servo_deg is not None and plan.reachable is not None
        for sample, leg_i in np.argwhere(~plan.reachable)[:max_items]:
            problems.append(f"sample {int(sample)} {LEGS[int(leg_i)].name}: out of reach")
        problems.extend(motor_limit_violations(plan.servo_deg, max_items))
        problems.extend(_joint_limit_violations(plan, max_items))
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
            "fix the gait file (feet within LEG_LIMIT: x ±35, y ±18, z 75-115 mm)",
        )


# ---------------------------------------------------------------------------------------
# Running a replay
# ---------------------------------------------------------------------------------------
@dataclass
class ReplayReport:
    """What a replay did.

    Attributes:
        planned: samples in the plan.
        sent: samples sent.
        period_s: the schedule's period.
        send_times: monotonic times (s) at which each sample's first frame was written.
        deadlines: their scheduled times.
        completed: True if every sample was sent.
        reason: why the replay stopped early ("" if it completed).
        stop_sent: whether stop and stand were written at the end.
        stop_message: what happened to stop/stand.
        stop_t: monotonic time of the stop (s).
        last_reply_t: monotonic time of the last valid heartbeat reply (s).
        heartbeats, heartbeat_retries, heartbeat_failures: heartbeat reads.
    """

    planned: int
    period_s: float
    sent: int = 0
    send_times: List[float] = field(default_factory=list)
    deadlines: List[float] = field(default_factory=list)
    completed: bool = False
    reason: str = ""
    stop_sent: bool = False
    stop_message: str = ""
    stop_t: float = 0.0
    last_reply_t: float = 0.0
    heartbeats: int = 0
    heartbeat_retries: int = 0
    heartbeat_failures: int = 0

    def period_errors_s(self) -> np.ndarray:
        """|actual - scheduled| interval between consecutive sends, s."""
        t = np.asarray(self.send_times)
        if t.size < 2:
            return np.zeros(0)
        return np.abs(np.diff(t) - self.period_s)

    def lateness_s(self) -> np.ndarray:
        """Send time minus deadline of every sample, s."""
        return np.asarray(self.send_times) - np.asarray(self.deadlines)

    def jitter_ms(self) -> Tuple[float, float, float]:
        """(p50, p99, max) of the period error, ms."""
        return jitter_stats_ms(self.period_errors_s())

    def summary(self) -> str:
        """A few lines for the user."""
        p50, p99, worst = self.jitter_ms()
        late = self.lateness_s()
        lines = [
            f"sent {self.sent}/{self.planned} samples every {self.period_s * 1000:.1f} ms"
            + ("" if self.completed else f"; stopped early: {self.reason}"),
            f"period error p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {worst:.3f} ms; "
            f"latest send {1000 * float(late.max()) if late.size else 0.0:.3f} ms after deadline",
            f"heartbeat reads {self.heartbeats} ({self.heartbeat_retries} retries, "
            f"{self.heartbeat_failures} without reply); {self.stop_message}",
        ]
        return "\n".join(lines)


def jitter_stats_ms(errors_s: np.ndarray) -> Tuple[float, float, float]:
    """(p50, p99, max) of absolute period errors given in s, returned in ms."""
    e = np.abs(np.asarray(errors_s, dtype=float)) * 1000.0
    if e.size == 0:
        return (0.0, 0.0, 0.0)
    return (float(np.percentile(e, 50)), float(np.percentile(e, 99)), float(e.max()))


class _LinkLost(Exception):
    pass


def run_replay(
    driver: Dogzilla,
    plan: ReplayPlan,
    *,
    link_timeout_s: Optional[float] = None,
    garbled_timeout_s: float = GARBLED_TIMEOUT_S,
    heartbeat: bool = True,
    lead_s: float = 0.02,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_sample: Optional[Callable[[int], None]] = None,
) -> ReplayReport:
    """Stream the plan on an absolute schedule; stop and stand on every way out.

    Link supervision (with ``heartbeat``): the battery is read every third of a period.
    The robot counts as *silent* when no byte at all has come back for ``link_timeout_s``
    and a last short confirmation read gets nothing either (so a stall of this process
    is not mistaken for a silent robot); corrupted replies are bytes, so a noisy link is
    not silent, but one that has given no valid reply for ``garbled_timeout_s`` is lost
    too. With the defaults a silent robot is noticed within one period of its last byte.

    Args:
        driver: an open driver.
        plan: a plan that passed :func:`require_safe` (checked again here).
        link_timeout_s: silence budget before the confirmation read (default one period
            less the confirmation window).
        garbled_timeout_s: longest time without a valid reply, s.
        heartbeat: supervise the link (reads between samples).
        lead_s: time from the call to the first deadline.
        clock: monotonic clock (s).
        sleep: sleep function (s).
        on_sample: called with k after sample k was sent.

    Returns:
        The report; ``completed`` is False when the link was lost (``reason`` says why).
        KeyboardInterrupt (SIGINT/SIGTERM) propagates after stop and stand were sent.
    """
    require_safe(plan)
    frames = plan.frames(driver.write_mode, driver.per_byte)  # encoded before the clock starts
    period = plan.period_s
    confirm_s = min(CONFIRM_S, period / 4.0)
    timeout = period - confirm_s if link_timeout_s is None else float(link_timeout_s)
    hb_interval = period * HEARTBEAT_FRACTION
    report = ReplayReport(planned=plan.n_samples, period_s=period)
    t0 = clock() + lead_s
    last_ok = clock()
    retries0 = driver.stats.retries

    def supervise(now: float) -> bool:
        """Raise _LinkLost if the robot is gone; True if a read was made (time passed)."""
        nonlocal last_ok
        if now - last_ok > garbled_timeout_s:
            raise _LinkLost(
                f"no valid reply from the robot for {1000 * (now - last_ok):.0f} ms, "
                "only corrupted ones (garbled link)"
            )
        alive = max(last_ok, driver.last_rx_t)
        if now - alive <= timeout:
            return False
        rx_before = driver.last_rx_t
        report.heartbeats += 1
        if driver.poll(P.BATTERY, 1, clock() + confirm_s) is not None:
            last_ok = report.last_reply_t = clock()
            return True
        report.heartbeat_failures += 1
        if driver.last_rx_t > rx_before:
            return True  # bytes came back: noisy, not silent
        silent_ms = 1000 * (clock() - alive)
        raise _LinkLost(f"no reply from the robot for {silent_ms:.0f} ms")

    try:
        for k in range(plan.n_samples):
            deadline = t0 + k * period
            while True:
                now = clock()
                if heartbeat and supervise(now):
                    continue
                if now >= deadline:
                    break
                due = last_ok + hb_interval
                if heartbeat and now >= due and deadline - now > SEND_MARGIN_S + 0.001:
                    alive = max(last_ok, driver.last_rx_t)
                    until = min(deadline - SEND_MARGIN_S, alive + timeout)
                    report.heartbeats += 1
                    if driver.poll(P.BATTERY, 1, until) is not None:
                        last_ok = report.last_reply_t = clock()
                    else:
                        report.heartbeat_failures += 1
                    continue
                wake = min(deadline, due) if heartbeat and due > now else deadline
                sleep(max(0.0, wake - now))
            t_sent = driver.write_frames(frames[k])
            report.send_times.append(t_sent)
            report.deadlines.append(deadline)
            report.sent = k + 1
            if on_sample is not None:
                on_sample(k)
        report.completed = True
    except _LinkLost as exc:
        report.reason = str(exc)
    except LinkError as exc:
        report.reason = exc.cause
    finally:
        report.heartbeat_retries = driver.stats.retries - retries0
        report.stop_t = clock()
        report.stop_sent, report.stop_message = driver.safe_stop()
    return report


def dry_run_frames(
    plan: ReplayPlan, mode: int = P.MODE_WRITE, per_byte: bool = False
) -> List[Tuple[float, bytes]]:
    """(time offset s, frame) of everything a replay sends, heartbeats left out.

    The battery check and the stand before the gait, the samples at their offsets, and
    stop and stand at the end.
    """
    out: List[Tuple[float, bytes]] = [(0.0, P.encode_read(P.BATTERY, 1))]
    out.extend((0.0, f) for f in stand_frames(mode))
    for k, sample in enumerate(plan.frames(mode, per_byte)):
        out.extend((k * plan.period_s, f) for f in sample)
    end = plan.duration_s
    out.extend((end, f) for f in stop_frames(mode) + stand_frames(mode))
    return out
