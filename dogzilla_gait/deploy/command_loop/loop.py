"""The command policy on the robot: one decision every half cycle from what the wire reads.

``dogzilla-gait deploy --policy policy.npz --vx VX --vy VY --yaw-rate WZ --duration S`` (or
``--path PATH.json``) runs a ``DogzillaCommand-v0`` policy. The samples keep one schedule,
``t0 + k * 20 ms`` on the monotonic clock; the half cycles hold 8 and 7 of them in turn
(:func:`~dogzilla_gait.policies.command_gait.half_cycle_ticks`). Every tick:

1. at its deadline the sample computed for it is sent (one LEG_POS frame);
2. the IMU roll, pitch and yaw registers are read (one request each, every reply awaited
   within :data:`~dogzilla_gait.deploy.closed_loop.plan.READ_WINDOW` of the tick); these
   reads are the link's heartbeat (silence, a garbled link, a paused deploy end the run
   as they end a replay);
3. on the last tick of a half cycle, the reading just taken is the decision's, as in the
   env, which reads the IMU one tick before the half cycle ends: the observation
   (:func:`~dogzilla_gait.policies.command_obs.command_observation`), the numpy actor, the
   next half cycle's gait (:func:`~dogzilla_gait.policies.command_gait.half_cycle_gait`,
   changed from the last within what the servos follow) and all its samples are computed,
   and checked (LEG_LIMIT, every joint step from the last target) before the next
   deadline, the first of that half. A read that missed its window leaves the decision on
   the tick before's reading (its own time: the yaw rate and the reference stay honest).

Each half cycle's command is asked of the plan's source as the half cycle is decided (a
schedule, or ``drive``'s keys, read after every tick by ``plan.on_tick``). The first half
cycle's gait is decided before the schedule starts, from the env's reset observation on
the reading after the stand; the ramp in is that gait's, its amplitude rising from the
stance by a smoothstep, and the reference heading starts at the yaw read on the ramp's
last tick. When the source has no command for the next half cycle (the schedule's end,
``q``), the ramp out runs the last gait down to the stance. Stop and stand on every way
out (the replay's machinery); a policy output or observation that is not finite
(NotFiniteError), or a target that breaks a limit, stops the run there (stop and stand
sent) and raises SafetyError.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Tuple

import numpy as np

from dogzilla_gait.deploy.closed_loop.loop import _SensingWatch
from dogzilla_gait.deploy.closed_loop.plan import (
    MIN_STALE_TICKS,
    READ_WINDOW,
    STARTING_READS,
    require_observable,
)
from dogzilla_gait.deploy.command_loop.plan import (
    IMU_READS,
    CommandPlan,
    CommandStep,
    Decision,
    ImuReading,
    checked_frames,
    command_tick_budget,
    decode_imu,
    gait_feet,
    gait_ticks,
    ramp_in_feet,
    ramp_out_feet,
)
from dogzilla_gait.deploy.replay.loop import (
    CONFIRM_S,
    ENDS_EARLY,
    GARBLED_TIMEOUT_S,
    MIN_LINK_TIMEOUT_S,
    SEND_MARGIN_S,
    ReplayReport,
    _LinkLost,
    _wait_for,
    _Watchdog,
    ended_early,
    stop_at_the_end,
)
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.deploy.wire.frames import feet_of_servo_deg
from dogzilla_gait.deploy.wire.halt import Halt
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies import command_gait
from dogzilla_gait.policies.kinematics import servo_to_joint
from dogzilla_gait.policies.steer import Twist

__all__ = ["CommandReport", "run_command_loop"]


@dataclass
class CommandReport(ReplayReport):
    """A replay's report, and what the policy decided.

    Attributes:
        decisions: half cycles the policy decided.
        stale_decisions: decisions on a reading older than their half cycle's last tick.
        decide_s: the time of each decision (observation, actor, gait, samples checked), s.
        zm_mm: the step height of every half cycle, mm.
        stroke_max_mm: the largest stroke component of every half cycle, mm.
        yaw_deg: the yaw each decision saw, deg.
    """

    decisions: int = 0
    stale_decisions: int = 0
    decide_s: List[float] = field(default_factory=list)
    zm_mm: List[float] = field(default_factory=list)
    stroke_max_mm: List[float] = field(default_factory=list)
    yaw_deg: List[float] = field(default_factory=list)

    def summary(self) -> str:
        """The replay's lines, and the policy's."""
        lines = [super().summary()]
        if self.decisions:
            ms = 1000 * np.asarray(self.decide_s)
            lines.append(
                f"policy decided {self.decisions} half cycles ({self.stale_decisions} on a "
                f"stale reading): step height {min(self.zm_mm):.1f}-{max(self.zm_mm):.1f} mm, "
                f"strokes up to {max(self.stroke_max_mm):.1f} mm; a decision took "
                f"{np.median(ms):.2f} ms median, {ms.max():.2f} ms max"
            )
        return "\n".join(lines)

    def record(self, decision: Decision, seconds: float) -> None:
        """Keep what a decision chose and how long it took."""
        self.decisions += 1
        self.decide_s.append(seconds)
        self.zm_mm.append(decision.gait.zm_mm)
        self.stroke_max_mm.append(float(np.max(np.abs(decision.gait.strokes_mm))))


def run_command_loop(
    driver: Dogzilla,
    plan: CommandPlan,
    *,
    link_timeout_s: Optional[float] = None,
    garbled_timeout_s: float = GARBLED_TIMEOUT_S,
    lead_s: float = 0.02,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> CommandReport:
    """Run the plan on the robot (module doc); stop and stand on every way out.

    Returns:
        The report (``completed`` False when the link was lost or deploy was paused).
        SessionEnded propagates after stop and stand were sent.

    Raises:
        SafetyError: the tick's reads do not fit in the period (nothing sent); or, after
            stop and stand were sent, a policy output that is not finite, a target outside
            LEG_LIMIT or a servo step the servos cannot follow (the message says which).
    """
    budget = command_tick_budget(plan, driver.write_mode, driver.per_byte, driver.baudrate)
    require_observable(budget, IMU_READS)
    report = CommandReport(planned=plan.n_samples, period_s=plan.period_s)
    period = plan.period_s
    timeout = max(period, MIN_LINK_TIMEOUT_S) if link_timeout_s is None else float(link_timeout_s)
    stale_limit = max(MIN_STALE_TICKS, int(math.ceil(max(timeout, garbled_timeout_s) / period)))
    watch = _SensingWatch(
        IMU_READS, garbled_timeout_s, driver, report, timeout, min(CONFIRM_S, period / 4.0),
        garbled_timeout_s, clock,
    )  # fmt: skip
    halt: Optional[SafetyError] = None
    retries0 = driver.stats.retries
    try:
        first = _first_reading(watch, plan, clock, garbled_timeout_s)
        watch.read_window_s = READ_WINDOW * period
        stream = _Stream(driver, plan, report, clock)
        stream.start(first)
        dog = _Watchdog(clock, period, watch.resume)  # this process's time from here
        _ticks(driver, plan, watch, dog, stream, stale_limit, lead_s, clock, sleep, report)
        report.completed = True
    except Halt as exc:
        halt = exc.error
        report.reason = exc.error.cause
    except ENDS_EARLY as exc:
        ended_early(report, exc)
    finally:
        stop_at_the_end(driver, report, clock, retries0)
    if halt is not None:
        raise SafetyError(
            f"the command policy stopped after {report.sent} of {report.planned} samples: "
            f"{halt.cause}; {report.stop_message}",
            halt.fix,
        )
    return report


def _first_reading(
    watch: _SensingWatch, plan: CommandPlan, clock: Callable[[], float], wait_s: float
) -> ImuReading:
    """The reading the first decision is made on (the env's reading after settling)."""
    for _ in range(STARTING_READS):
        if watch.beat(clock() + wait_s) and watch.fresh is not None:
            return decode_imu(watch.fresh, -plan.n_ramp)
    raise _LinkLost("no reply to the IMU reads (IMU_ROLL, IMU_PITCH, IMU_YAW) before the start")


class _Stream:
    """The samples to send, extended by each decision: checked frames, sample by sample.

    Args:
        driver: the open driver (its write mode; its last servo read is where the first
            step is checked from).
        plan: the run.
        report: where the decisions are kept.
        clock: to time the decisions.
    """

    def __init__(
        self, driver: Dogzilla, plan: CommandPlan, report: CommandReport, clock: Callable
    ) -> None:
        self.plan = plan
        self.report = report
        self.clock = clock
        self.mode, self.per_byte = driver.write_mode, driver.per_byte
        self.frames: List[List[bytes]] = []
        self.first = ImuReading((0.0, 0.0, 0.0), -plan.n_ramp)
        self.step: CommandStep = plan.step()
        self.previous = _start_pose(driver, plan)
        self.half = 1  # the half cycle decided next, on the last tick of the one before
        self.deciding_tick = int(command_gait.half_cycle_ticks(0, plan.period_s)[-1])
        self.ended = False  # the ramp out is in the frames

    def _extend(self, feet_mm: np.ndarray) -> None:
        try:
            frames, self.previous = checked_frames(
                feet_mm, self.previous, self.plan.calibration, len(self.frames),
                self.mode, self.per_byte,
            )  # fmt: skip
        except SafetyError as exc:
            raise Halt(exc) from None
        self.frames.extend(frames)
        if self.plan.n_halves is None:  # open-ended: the samples known so far
            self.report.planned = len(self.frames)

    def _decide(self, half: int, reading: ImuReading, command: Twist) -> Decision:
        """The decision (observation, actor, gait: what a decision costs, timed)."""
        start = self.clock()
        try:
            if half == 0:
                decision = self.step.first(reading, command)
            else:
                decision = self.step.next(half, reading, command)
        except SafetyError as exc:  # NotFiniteError: nothing derived from it is sent
            raise Halt(exc) from None
        self.report.record(decision, self.clock() - start)
        self.report.yaw_deg.append(float(reading.imu_deg[2]))
        return decision

    def start(self, first: ImuReading) -> None:
        """The first half cycle's gait, its ramp in and its samples."""
        self.first = first
        command = self.plan.commands.command(0)
        decision = self._decide(0, first, Twist() if command is None else command)
        ticks = command_gait.half_cycle_ticks(0, self.plan.period_s)
        plan = self.plan
        self._extend(
            np.concatenate(
                [
                    ramp_in_feet(decision.gait, plan.n_ramp, plan.stance_mm),
                    gait_feet(decision.gait, ticks),
                ]
            )  # fmt: skip
        )

    def after(self, tick: int, reading: ImuReading) -> None:
        """After gait tick ``tick``'s reads: anchor the heading, or decide the next half
        (or, when the commands have ended, append the ramp out)."""
        if tick == -1:
            self.step.anchor(reading)
        if self.ended or tick != self.deciding_tick:
            return
        if reading.tick != tick:
            self.report.stale_decisions += 1
        plan, half = self.plan, self.half
        command = plan.commands.command(half)
        if command is None:
            gait = self.step.gait
            assert gait is not None
            self._extend(ramp_out_feet(gait, gait_ticks(half), plan.n_ramp, plan.stance_mm))
            self.ended = True
            return
        decision = self._decide(half, reading, command)
        ticks = command_gait.half_cycle_ticks(half, plan.period_s)
        self._extend(gait_feet(decision.gait, ticks))
        self.half, self.deciding_tick = half + 1, int(ticks[-1])


def _start_pose(driver: Dogzilla, plan: CommandPlan) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """Where the servos are: the stance read back after the stand (when it was read)."""
    start = driver.last_servo_read_deg
    if start is None:
        return None
    servo = np.asarray(start, dtype=float)
    calibration = plan.calibration
    return servo_to_joint(servo, calibration)[None], feet_of_servo_deg(servo, calibration)[None]


def _ticks(
    driver: Dogzilla,
    plan: CommandPlan,
    watch: _SensingWatch,
    dog: _Watchdog,
    stream: _Stream,
    stale_limit: int,
    lead_s: float,
    clock: Callable[[], float],
    sleep: Callable[[float], None],
    report: CommandReport,
) -> None:
    """Every sample on its deadline, the IMU reads after it, a decision where a half ends."""
    period = plan.period_s
    reading = stream.first
    stale = 0
    t0 = clock() + lead_s
    k = 0
    while True:
        deadline = t0 + k * period
        _wait_for(deadline, watch, dog, sleep)
        report.send_times.append(driver.write_frames(stream.frames[k]))
        report.deadlines.append(deadline)
        report.sent = k + 1
        if stream.ended and k + 1 == len(stream.frames):
            break
        watch.fresh = None
        watch.beat_by(deadline + period - SEND_MARGIN_S, dog)
        tick = k - plan.n_ramp
        if watch.fresh is not None:
            reading, stale = decode_imu(watch.fresh, tick), 0
        else:
            stale += 1
            if stale > stale_limit:
                raise _LinkLost(f"the robot left the IMU reads unanswered for {stale} ticks")
        stream.after(tick, reading)
        if plan.on_tick is not None:
            plan.on_tick(k, report)
        k += 1
