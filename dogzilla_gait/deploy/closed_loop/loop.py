"""The closed loop on the robot: a residual policy acting every tick on what the wire reads.

``dogzilla-gait deploy GAIT.json --policy policy.npz`` runs a policy exported from
``DogzillaResidual-v0`` on the robot. Every tick (the policy's control period):

1. at the tick's absolute deadline ``t0 + k * period`` the foot targets computed for it are
   sent (one LEG_POS frame), after the same checks as a replay: LEG_LIMIT and the servo
   step from the targets sent before (the first from the pose read back);
2. the registers the policy observes are read (IMU roll and pitch, and the twelve servo
   angles when its layout holds them), one request each, its reply awaited within the
   first :data:`READ_WINDOW` of the tick (a reply that misses it leaves the tick on the
   reading before: a stale tick); these reads are the link's heartbeat too
   (:class:`_SensingWatch`), so silence and a garbled link end the loop as they end a
   replay;
3. :class:`ClosedLoopStep`, the pure part, turns those readings into the observation with
   :func:`~dogzilla_gait.policies.residual_obs.residual_observation` (the function the env
   builds its observation with), runs the numpy actor, and adds the residuals to the gait
   table's feet at the driver's own phase (:mod:`dogzilla_gait.policies.residual`): the
   targets of the next tick.

What is read after tick ``t``'s send acts at tick ``t + 1``: the wire delivers a reading
one tick late, which is the env's ``obs_latency_ticks = 1``; a policy trained with more
latency gets the rest from a :class:`~dogzilla_gait.policies.residual_obs.WireDelay`, and
one trained with none is refused (the wire cannot give it).

Around the loop the replay's ramps: in from the feet read back after the stand command to
the gait table at phase 0 (the samples of :func:`~dogzilla_gait.deploy.replay.plan.plan_replay`),
out from the last targets to the stance. Stop and stand on every way out is the driver's
and the replay's machinery (:mod:`dogzilla_gait.deploy.replay.loop`: watchdog, link watch,
``safe_stop``); a policy output that is not finite, or a target that breaks a limit, stops
the loop there (stop and stand sent) and raises SafetyError.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.closed_loop.plan import (
    MIN_STALE_TICKS,
    READ_WINDOW,
    STARTING_READS,
    ClosedLoopPlan,
    ClosedLoopStep,
    LoopLayout,
    SensorRead,
    TickResult,
    budget_lines,
    check_trajectory_generator,
    decode_reading,
    loop_layout,
    plan_closed_loop,
    require_observable,
    tick_link_budget,
)
from dogzilla_gait.deploy.replay.loop import (
    CONFIRM_S,
    ENDS_EARLY,
    GARBLED_TIMEOUT_S,
    MIN_LINK_TIMEOUT_S,
    SEND_MARGIN_S,
    ReplayReport,
    _LinkLost,
    _LinkWatch,
    _wait_for,
    _Watchdog,
    ended_early,
    stop_at_the_end,
)
from dogzilla_gait.deploy.replay.on_robot import check_model_hash as check_gait_model_hash
from dogzilla_gait.deploy.replay.on_robot import deploy_on_robot, say, warn
from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.deploy.wire.frames import (
    feet_of_servo_deg,
    leg_position_frames,
)
from dogzilla_gait.deploy.wire.halt import Halt, checked_step
from dogzilla_gait.errors import ArtifactError, ParameterError, SafetyError
from dogzilla_gait.policies import residual_obs
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import GaitFile
from dogzilla_gait.policies.kinematics import servo_to_joint

__all__ = ["ClosedLoopReport", "deploy_policy", "run_closed_loop"]


# ---------------------------------------------------------------------------------------
# the loop on the robot
# ---------------------------------------------------------------------------------------
@dataclass
class ClosedLoopReport(ReplayReport):
    """A replay's report, and what the policy did.

    Attributes:
        stale_ticks: ticks that acted on a reading older than the last tick's.
        times_s: send time of every policy tick, s (monotonic).
        residuals_mm: the residuals of every policy tick, ``(4, 3)`` mm each.
        phase_rates: its phase-rate change per tick.
        imu_deg: the (roll, pitch) reading each policy tick acted on, degrees.
    """

    stale_ticks: int = 0
    times_s: List[float] = field(default_factory=list)
    residuals_mm: List[np.ndarray] = field(default_factory=list)
    phase_rates: List[float] = field(default_factory=list)
    imu_deg: List[np.ndarray] = field(default_factory=list)

    def summary(self) -> str:
        """The replay's lines, and the policy's."""
        lines = [super().summary()]
        if self.residuals_mm:
            r = np.abs(np.asarray(self.residuals_mm))
            lines.append(
                f"policy ticks {len(self.residuals_mm)}: |residual| mean {r.mean():.2f} mm, "
                f"max {r.max():.2f} mm; phase rate {np.mean(self.phase_rates):+.3f} mean; "
                f"{self.stale_ticks} ticks on a stale reading"
            )
        return "\n".join(lines)


class _SensingWatch(_LinkWatch):
    """The replay's link watch whose heartbeat is the policy's own reads (one per register).

    A tick's reads either all arrive (:attr:`fresh` holds their replies) or the tick acts
    on the last complete reading; any valid reply is a sign of life.
    """

    def __init__(self, reads: Sequence[SensorRead], read_window_s: float, *args: Any) -> None:
        super().__init__(*args)
        self.reads = tuple(reads)
        self.read_window_s = read_window_s
        self.fresh: Optional[List[bytes]] = None

    def beat(self, until: float) -> bool:
        # The reads keep to the first part of the tick: the policy's step and the next
        # send get the rest, so a slow reply costs a stale reading, never a late send.
        until = min(until, self.clock() + self.read_window_s)
        self.report.heartbeats += 1
        replies: List[bytes] = []
        for read in self.reads:
            # One request per register and tick, its reply awaited to the end of the
            # window (the budget's count): a late reply still counts, a re-sent request
            # would throw it away.
            window = max(until - self.clock(), 1e-4)
            data = self.driver.poll(read.address, read.n, until, attempt_s=window)
            if data is None:
                break
            replies.append(data)
            self.last_ok = self.report.last_reply_t = self.clock()
        if len(replies) == len(self.reads):
            self.fresh = replies
            return True
        self.report.heartbeat_failures += 1
        return bool(replies)


def run_closed_loop(
    driver: Dogzilla,
    plan: ClosedLoopPlan,
    *,
    link_timeout_s: Optional[float] = None,
    garbled_timeout_s: float = GARBLED_TIMEOUT_S,
    lead_s: float = 0.02,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_tick: Optional[Callable[[int, Optional[TickResult]], None]] = None,
) -> ClosedLoopReport:
    """Run the plan on the robot: a drift-free schedule, reads, policy, checked sends.

    Args:
        driver: an open :class:`~dogzilla_gait.deploy.wire.driver.Dogzilla` (its last servo
            read, after the stand, is where the first servo step is checked from).
        plan: from :func:`plan_closed_loop`.
        link_timeout_s: silence budget (default one period, at least 0.1 s).
        garbled_timeout_s: longest time without a valid reply, s.
        lead_s: time from the call to the first deadline, s.
        clock: monotonic clock, s.
        sleep: sleep function, s.
        on_tick: called with (sample index, the policy's step or None) after each send.

    Returns:
        The report (``completed`` False when the link was lost or deploy was paused).
        SessionEnded propagates after stop and stand were sent.

    Raises:
        SafetyError: the tick's reads do not fit in the period (nothing sent); or, after
            stop and stand were sent, a policy output that is not finite, a target outside
            LEG_LIMIT or a servo step the servos cannot follow (the message says which).
    """
    _check_tick_budget(driver, plan)
    report = ClosedLoopReport(planned=plan.n_samples, period_s=plan.period_s)
    watch, stale_limit = _sensing_watch(
        driver, plan, report, link_timeout_s, garbled_timeout_s, clock
    )
    previous = _start_pose(driver, plan)
    halt: Optional[SafetyError] = None
    retries0 = driver.stats.retries
    try:
        fresh = _first_reading(watch, plan, garbled_timeout_s, clock)
        dog = _Watchdog(clock, plan.period_s, watch.resume)  # this process's time from here
        step = ClosedLoopStep(
            plan.policy,
            plan.layout,
            plan.params,
            plan.target_speed_mps,
            decode_reading(fresh, plan.calibration),
        )
        _tick_loop(
            driver,
            plan,
            watch,
            dog,
            step,
            previous,
            stale_limit,
            lead_s,
            clock,
            sleep,
            on_tick,
            report,
        )
        report.completed = True
    except Halt as exc:
        halt = exc.error
        report.reason = exc.error.cause
    except ENDS_EARLY as exc:
        ended_early(report, exc)
    finally:
        stop_at_the_end(driver, report, clock, retries0)
    if halt is not None:
        raise _stopped(report, halt)
    return report


def _stopped(report: ClosedLoopReport, halt: SafetyError) -> SafetyError:
    """The error of a loop a safety stop ended: how far it got, why, and the stop's outcome."""
    return SafetyError(
        f"the closed loop stopped after {report.sent} of {report.planned} samples: "
        f"{halt.cause}; {report.stop_message}",
        halt.fix,
    )


def _check_tick_budget(driver: Dogzilla, plan: ClosedLoopPlan) -> None:
    """Refuse a plan whose tick reads do not fit in the period (nothing sent)."""
    reads = plan.layout.reads
    mode, per_byte = driver.write_mode, driver.per_byte
    require_observable(
        tick_link_budget(plan.first_frames(mode, per_byte), plan.period_s, reads, driver.baudrate),
        reads,
    )


def _sensing_watch(
    driver: Dogzilla,
    plan: ClosedLoopPlan,
    report: ClosedLoopReport,
    link_timeout_s: Optional[float],
    garbled_timeout_s: float,
    clock: Callable[[], float],
) -> Tuple[_SensingWatch, int]:
    """The link watch over the policy's reads, and how many stale ticks in a row end it."""
    period = plan.period_s
    timeout = max(period, MIN_LINK_TIMEOUT_S) if link_timeout_s is None else float(link_timeout_s)
    stale_limit = max(MIN_STALE_TICKS, int(math.ceil(max(timeout, garbled_timeout_s) / period)))
    confirm_s = min(CONFIRM_S, period / 4.0)
    watch = _SensingWatch(
        plan.layout.reads,
        READ_WINDOW * period,
        driver,
        report,
        timeout,
        confirm_s,
        garbled_timeout_s,
        clock,
    )
    return watch, stale_limit


def _start_pose(driver: Dogzilla, plan: ClosedLoopPlan) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """Where the servos are: the stance read back after the stand (when it was read)."""
    start = driver.last_servo_read_deg
    if start is None:
        return None
    return (
        servo_to_joint(np.asarray(start, dtype=float), plan.calibration)[None],
        feet_of_servo_deg(start, plan.calibration)[None],
    )


def _first_reading(
    watch: _SensingWatch,
    plan: ClosedLoopPlan,
    garbled_timeout_s: float,
    clock: Callable[[], float],
) -> List[bytes]:
    """The reading the loop starts from (the env's reading after settling), or _LinkLost."""
    # Before the schedule, so each attempt may wait as long as a read of the vendor library.
    watch.read_window_s = garbled_timeout_s
    for _ in range(STARTING_READS):
        if watch.beat(clock() + garbled_timeout_s) and watch.fresh is not None:
            break
    else:
        raise _LinkLost(
            f"no reply to the policy's reads ({_names(plan.layout.reads)}) before the start"
        )
    watch.read_window_s = READ_WINDOW * plan.period_s
    return watch.fresh


def _tick_loop(
    driver: Dogzilla,
    plan: ClosedLoopPlan,
    watch: _SensingWatch,
    dog: _Watchdog,
    step: ClosedLoopStep,
    previous: Optional[Tuple[np.ndarray, np.ndarray]],
    stale_limit: int,
    lead_s: float,
    clock: Callable[[], float],
    sleep: Callable[[float], None],
    on_tick: Optional[Callable[[int, Optional[TickResult]], None]],
    report: ClosedLoopReport,
) -> None:
    """Every sample on its deadline: its frames checked and sent, then the next reading."""
    period = plan.period_s
    mode, per_byte = driver.write_mode, driver.per_byte
    outs = plan.ramp_out_amplitudes
    stale = 0
    t0 = clock() + lead_s
    for k in range(plan.n_samples):
        tick: Optional[TickResult] = None
        if k < plan.n_ramp:
            frames = leg_position_frames(plan.ramp_in_mm[k], mode, per_byte)
        else:
            frames, tick = _next_frames(k, plan, step, outs, mode, per_byte)
        previous = _check_step(frames, previous, plan, k)
        deadline = t0 + k * period
        _wait_for(deadline, watch, dog, sleep)
        report.send_times.append(driver.write_frames(frames))
        report.deadlines.append(deadline)
        report.sent = k + 1
        if tick is not None:
            _log(report, tick, report.send_times[-1])
        if on_tick is not None:
            on_tick(k, tick)
        if k + 1 == plan.n_samples:
            break
        watch.fresh = None
        watch.beat_by(deadline + period - SEND_MARGIN_S, dog)
        if watch.fresh is not None:
            step.observe(decode_reading(watch.fresh, plan.calibration))
            stale = 0
            continue
        stale += 1
        report.stale_ticks += int(plan.n_ramp <= k + 1 < plan.n_ramp + plan.n_ticks)
        if stale > stale_limit:
            raise _LinkLost(
                f"the robot left the policy's reads ({_names(plan.layout.reads)}) unanswered "
                f"for {stale} ticks"
            )


def _names(reads: Sequence[SensorRead]) -> str:
    return ", ".join(r.name for r in reads)


def _next_frames(
    k: int,
    plan: ClosedLoopPlan,
    step: ClosedLoopStep,
    outs: np.ndarray,
    mode: int,
    per_byte: bool,
) -> Tuple[List[bytes], Optional[TickResult]]:
    """The frames of sample ``k`` after the ramp-in: the policy's, or the ramp-out's."""
    j = k - plan.n_ramp - plan.n_ticks
    try:
        if j < 0:
            tick = step.act()
            return leg_position_frames(tick.feet_mm, mode, per_byte), tick
        return leg_position_frames(
            step.ramp_out(float(outs[j]), plan.stance_mm), mode, per_byte
        ), None
    except SafetyError as exc:  # NotFiniteError, a limit: nothing of it is sent
        raise Halt(exc) from None


CLOSED_LOOP_FIX = (
    "retrain with a smaller residual_mm or action_rate_weight higher, or "
    "deploy the gait without --policy"
)


def _check_step(
    frames: List[bytes],
    previous: Optional[Tuple[np.ndarray, np.ndarray]],
    plan: ClosedLoopPlan,
    k: int,
) -> Tuple[np.ndarray, np.ndarray]:
    """The servo step from the targets sent last to these (decoded bytes), or Halt."""
    return checked_step(frames, previous, plan.calibration, plan.period_s, k, CLOSED_LOOP_FIX)


def _log(report: ClosedLoopReport, tick: TickResult, t: float) -> None:
    report.times_s.append(t)
    report.residuals_mm.append(tick.residual_mm.copy())
    report.phase_rates.append(tick.phase_rate)
    report.imu_deg.append(
        np.degrees(np.asarray(tick.observation[:2], dtype=float) * residual_obs.ANGLE_SCALE_RAD)
    )


# ---------------------------------------------------------------------------------------
# the command: deploy GAIT.json --policy POLICY.npz
# ---------------------------------------------------------------------------------------
def deploy_policy(
    request: DeployRequest, gait: GaitFile, params: GaitParams, calibration: Any
) -> int:
    """``deploy GAIT.json --policy POLICY.npz``: everything checked, then the closed loop.

    The policy file (schema, model hash, a layout the driver can read, the gait table it
    was trained on), the plan (the open-loop table inside the limits) and the link budget
    of a tick are checked before the port is opened; ``request.dry_run`` stops there.

    Args:
        request: what ``deploy`` was asked (``request.policy`` the policy file).
        gait: the gait file ``request.gait`` holds.
        params: its parameters at ``request.speed_mps``.
        calibration: this robot's calibration (None: the assumed one).

    Returns:
        The exit status (:func:`~dogzilla_gait.deploy.replay.on_robot.deploy_on_robot`).
    """
    from dogzilla_gait.errors import ConfigError
    from dogzilla_gait.policies.actor import load_policy

    if request.policy is None:
        raise ConfigError("no policy file given", "pass --policy POLICY.npz")
    policy = load_policy(request.policy)
    layout = loop_layout(policy)
    speed = _check_policy_request(request, policy, layout, gait)
    _check_policy_model(policy, request.allow_model_mismatch)

    def make_plan(stance_mm: Any = (0.0, 0.0, 105.0)) -> ClosedLoopPlan:
        return plan_closed_loop(
            policy,
            layout,
            params,
            speed,
            cycles=request.cycles,
            duration_s=request.duration_s,
            ramp_s=request.ramp_s,
            stance_mm=stance_mm,
            calibration=calibration,
        )

    plan = make_plan()  # checked before any port is opened
    check_gait_model_hash(gait.model_hash, request.allow_model_mismatch)
    print(_policy_line(request, policy, layout, params, plan, speed))
    _check_link_budget(request, plan, layout)
    if request.dry_run:
        print("dry run: the policy's targets depend on what it reads; port not opened")
        return 0
    return deploy_on_robot(request, make_plan, calibration, run=run_closed_loop)


def _check_policy_request(
    request: DeployRequest, policy: Any, layout: LoopLayout, gait: GaitFile
) -> float:
    """Refuse what the policy cannot run with (command, speed, table, period); the speed."""
    from dogzilla_gait.errors import ConfigError

    if request.command != "feet":
        raise ConfigError(
            "--policy corrects foot targets (LEG_POS); --command motors cannot carry them",
            "drop --command motors",
        )
    if request.speed_mps is None:
        raise ParameterError(
            "--policy needs the commanded speed it observes", "give --speed, e.g. --speed 0.1"
        )
    speed = float(request.speed_mps)
    check_trajectory_generator(policy, gait, request.gait, speed)
    if request.period_s is not None and abs(request.period_s - layout.period_s) > 1e-9:
        raise ParameterError(
            f"--period {request.period_s:g}: the policy acts every {layout.period_s:g} s, the "
            "control period it was trained at",
            "drop --period",
        )
    return speed


def _check_policy_model(policy: Any, allow_model_mismatch: bool) -> None:
    """Check the policy's model hash against this install's (a warning when unknown)."""
    from dogzilla_gait.policies.actor import check_model_hash
    from dogzilla_gait.policies.gait_file import model_hash

    current = None
    try:
        current = model_hash()
    except ArtifactError as exc:
        warn(f"cannot compute this install's model hash ({exc.cause}): policy not checked")
    if current is not None:
        check_model_hash(policy, current, allow_model_mismatch)
        if policy.model_hash not in (None, current):
            warn(f"the policy was trained on model {policy.model_hash}: running anyway")


def _policy_line(
    request: DeployRequest,
    policy: Any,
    layout: LoopLayout,
    params: GaitParams,
    plan: ClosedLoopPlan,
    speed: float,
) -> str:
    """The line that says which policy runs on which gait, and how."""
    names = policy.action_fields
    return (
        f"policy {request.policy}: {policy.metadata['env_id']}, {len(policy.obs_fields)} "
        f"observations ({'IMU and servo angles' if layout.servo_readback else 'IMU'}, "
        f"{layout.latency_ticks} tick late), {len(names)} actions; on {request.gait} at "
        f"{speed:g} m/s (T = {params.period_s:g} s): {plan.n_ticks} policy ticks every "
        f"{layout.period_s * 1000:.1f} ms between ramps of {plan.n_ramp} samples"
    )


def _check_link_budget(request: DeployRequest, plan: ClosedLoopPlan, layout: LoopLayout) -> None:
    """Say the tick's link budget, and refuse one whose reads do not fit."""
    budget = tick_link_budget(
        plan.first_frames(request.write_mode, request.per_byte), layout.period_s, layout.reads
    )
    for line in budget_lines(budget, layout.reads):
        say(line)
    require_observable(budget, layout.reads)
