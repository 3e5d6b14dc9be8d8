"""``deploy --vx/--vy/--yaw-rate/--path``: a command schedule, checked whole before the port
opens, then played with or without heading hold.

:func:`plan_steered` reads the schedule (:mod:`.schedule`), turns it into cycles of the
gait file's gaits (:func:`~.plan.schedule_cycles`), and checks every gait, every change
the run can ask (heading corrections included, :func:`~.plan.precheck`) and the run's
samples with its ramps (the replay's :func:`~dogzilla_gait.deploy.replay.plan.require_safe`
of the uncorrected run). Without heading hold the run is a replay plan like any other (the
replay's loop, ``--log``, ``--dry-run``); with it, :func:`~.loop.run_steered` plays it and
the IMU yaw read each tick corrects each next cycle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence

from dogzilla_gait.deploy.replay.plan import ReplayPlan, require_safe
from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.deploy.steering.cycles import Changes, describe
from dogzilla_gait.deploy.steering.heading import HeadingHold
from dogzilla_gait.deploy.steering.loop import SteeredReport, SteeredRun, run_steered
from dogzilla_gait.deploy.steering.plan import (
    REST,
    CycleCommand,
    ScheduleCycles,
    last_gaits,
    nominal_plan,
    precheck,
    schedule_cycles,
)
from dogzilla_gait.deploy.steering.schedule import (
    GaitSource,
    Segment,
    check_duration,
    load_path,
)
from dogzilla_gait.deploy.steering.stream import SteeredStream, require_ramps
from dogzilla_gait.deploy.wire.frames import DEFAULT_STANCE_MM
from dogzilla_gait.errors import ConfigError, ParameterError, SafetyError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.steer import Twist


def asks_steering(request: DeployRequest) -> bool:
    """True when the request names a sideways speed, a yaw rate or a path."""
    return bool(request.path) or bool(request.vy_mps) or bool(request.wz_radps)


def refuse_commands_beside_path(request: DeployRequest) -> None:
    """Refuse a command or a length given beside ``--path`` (the path holds both).

    Raises:
        ConfigError: names the first such flag.
    """
    given = [
        flag
        for flag, value in (
            ("--vx/--speed", request.speed_mps),
            ("--vy", request.vy_mps),
            ("--yaw-rate", request.wz_radps),
            ("--duration", request.duration_s),
            ("--cycles", request.cycles),
        )  # fmt: skip
        if value is not None
    ]
    if given:
        raise ConfigError(
            f"--path gives the commands and their durations; {given[0]} cannot go with it",
            f"drop {given[0]}, or drop --path",
        )


def request_segments(request: DeployRequest, source: GaitSource, changes: Changes) -> List[Segment]:
    """The schedule the request asks: its path file, or one command for a duration.

    Raises:
        ConfigError: a path together with a command or a length.
        ParameterError: a bad path or command (the segment named).
    """
    if request.path:
        refuse_commands_beside_path(request)
        segments = load_path(request.path)
    else:
        twist = Twist(request.speed_mps or 0.0, request.vy_mps or 0.0, request.wz_radps or 0.0)
        if request.duration_s is not None:
            duration = check_duration(request.duration_s, "--duration")
        else:
            cycles = 1.0 if request.cycles is None else request.cycles
            source.require(twist, "the command")
            duration = check_duration(cycles * changes.gait(twist).period_s, "--cycles")
        segments = [Segment(twist, duration)]
    for n, segment in enumerate(segments):
        where = f"{request.path}: segment {n}" if request.path else "the command"
        source.require(segment.twist, where)
    return segments


@dataclass
class SteeredDeploy:
    """A checked steered deploy: what ``deploy`` prints, sends and runs.

    Attributes:
        nominal: the run without heading corrections, from the default stance.
        make_plan: the plan from a stance read back (a ReplayPlan, or with heading hold a
            :class:`~.loop.SteeredRun`), checked again from there.
        run: the loop for ``make_plan``'s plans (None: the replay's).
        lines: what to tell the user about the schedule and its checks.
        heading_hold: whether heading hold is on.
    """

    nominal: ReplayPlan
    make_plan: Callable[..., Any]
    run: Optional[Callable[..., Any]]
    lines: List[str]
    heading_hold: bool


def plan_steered(
    request: DeployRequest, gait: Any, calibration: Optional[Calibration] = None
) -> SteeredDeploy:
    """Check the schedule, every gait and change it asks, and its samples (module doc).

    Raises:
        DogzillaError: whatever is refused, before any port is opened.
    """
    source = GaitSource(gait, request.gait)
    period = source.sample_period_s if request.period_s is None else float(request.period_s)
    if not 0.001 <= period <= 1.0:
        raise ParameterError(f"period = {period} s is outside [0.001, 1]", "use e.g. 0.02")
    if request.command != "feet":
        raise ConfigError("a steered gait streams foot positions only", "drop --command motors")
    changes = Changes(source.gait_for, period, calibration)
    segments = request_segments(request, source, changes)
    cycles = schedule_cycles(segments, changes, exact=source.is_table, rest=_rest(source, changes))
    hold_on = request.heading_hold and source.is_table
    wz_box = source.box()[2]

    n_ramp = int(round(request.ramp_s / period))

    def player() -> ScheduleCycles:
        hold = HeadingHold() if hold_on else None
        return ScheduleCycles(cycles, changes, wz_box, hold, ramp_in_s=n_ramp * period)

    checked = precheck(player())
    nominal = nominal_plan(player(), period, n_ramp, DEFAULT_STANCE_MM, calibration)
    require_safe(nominal)
    ends = last_gaits(player())
    require_ramps(ends, period, n_ramp, DEFAULT_STANCE_MM, calibration)
    lines = _schedule_lines(segments, cycles, changes, checked, hold_on, request, source)

    def make_plan(stance_mm: Any = DEFAULT_STANCE_MM) -> Any:
        plain = nominal_plan(player(), period, n_ramp, stance_mm, calibration)
        require_safe(plain)  # the ramps from where the feet are
        if not hold_on:
            return plain
        require_ramps(ends, period, n_ramp, stance_mm, calibration)
        chooser = player()
        stream = SteeredStream(chooser.first(), chooser, period, n_ramp, stance_mm)
        return SteeredRun(
            stream, chooser.observe, calibration, planned=plain.n_samples,
            notes=lambda report: _notes(report, chooser),
        )  # fmt: skip

    run = _run_steered if hold_on else None
    return SteeredDeploy(nominal, make_plan, run, lines, hold_on)


def _rest(source: GaitSource, changes: Changes) -> Optional[Twist]:
    """The zero command, when a table walks it (the ramps then mark time)."""
    if not source.is_table:
        return None
    try:
        changes.gait(Twist())
    except (ParameterError, SafetyError):
        return None
    return Twist()


def _run_steered(dog: Any, plan: SteeredRun, link_timeout_s: Optional[float] = None) -> Any:
    return run_steered(dog, plan, link_timeout_s=link_timeout_s)


def _notes(report: SteeredReport, chooser: ScheduleCycles) -> None:
    report.corrections_radps = list(chooser.corrections)
    report.errors_deg = list(chooser.errors_deg)


def _schedule_lines(
    segments: Sequence[Segment],
    cycles: Sequence[CycleCommand],
    changes: Changes,
    checked: int,
    hold_on: bool,
    request: DeployRequest,
    source: GaitSource,
) -> List[str]:
    """The schedule as played (whole cycles), the blends, and what was checked."""
    lines = []
    for n, segment in enumerate(segments):
        mine = [c for c in cycles if c.segment == n]
        gait = changes.gait(mine[0].twist)
        played = len(mine) * gait.period_s
        scaled = "" if mine[0].twist == segment.twist else f" at {describe(mine[0].twist)}"
        lines.append(
            f"segment {n}: {describe(segment.twist)} for {segment.duration_s:g} s: "
            f"{len(mine)} cycles of {gait.period_s:g} s = {played:.2f} s{scaled}"
        )
    if cycles[0].segment == REST:
        lines.append("one cycle of the zero command before and after: the ramps mark time")
    blends = sum(1 for c in cycles if c.segment == -1)
    if blends:
        lines.append(f"{blends} blend cycles between segments (a direct change is too steep)")
    if hold_on:
        lines.append(
            f"heading hold on: {checked} changes checked with every correction the PI can ask"
            " (--no-heading-hold to turn it off)"
        )
    elif request.heading_hold and not source.is_table:
        lines.append("heading hold off: a version-1 file walks straight only")
    else:
        lines.append(f"heading hold off; {checked} changes checked")
    return lines
