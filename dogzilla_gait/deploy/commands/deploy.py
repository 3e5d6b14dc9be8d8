"""``dogzilla-gait deploy``: replay a gait (or run a policy) on the robot.

:func:`run_deploy` turns the command line into a
:class:`~dogzilla_gait.deploy.replay.request.DeployRequest` and hands it to
:func:`deploy_gait`, which Python callers may call as well. Only numpy, pyserial and
:mod:`dogzilla_gait.policies` are imported: it runs on the robot's Raspberry Pi without
MuJoCo, gymnasium or torch (``emulate`` is :mod:`dogzilla_gait.commands.emulate`, on the
PC).
"""

from __future__ import annotations

import argparse
import math
from typing import Any, Optional

from dogzilla_gait.arguments import add
from dogzilla_gait.deploy.replay.on_robot import check_model_hash, deploy_on_robot, say, warn
from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.deploy.wire import protocol
from dogzilla_gait.errors import ConfigError, ParameterError

SPEED_MATCH_MPS = 0.025  # a --speed farther than this from every table row is warned about


# ---------------------------------------------------------------------------------------
# deploy
# ---------------------------------------------------------------------------------------
def configure_deploy(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``deploy``."""
    parser.add_argument(
        "gait",
        metavar="GAIT.json",
        nargs="?",
        help="gait file to replay (none with a command policy's --policy)",
    )
    add(parser, "--port")
    parser.add_argument(
        "--vx",
        "--speed",
        dest="speed",
        type=float,
        help="forward speed, m/s (a version-1 file: picks from per_speed; a steering table:"
        " the command's vx)",
    )
    _add_steering_arguments(parser)
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--cycles", type=float, help="gait cycles to play (default 1)")
    length.add_argument("--duration", type=float, help="gait time to play, s")
    parser.add_argument(
        "--period", type=float, help="sample period, s (default: the gait file's, thesis 0.034)"
    )
    add(parser, "--dry-run", "print the frames, do not open the port")
    parser.add_argument(
        "--ramp", type=float, default=DeployRequest.ramp_s, help="ramp in/out duration, s"
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=DeployRequest.settle_s,
        help="wait after the stand command, s",
    )
    parser.add_argument(
        "--command",
        choices=("feet", "motors"),
        default=DeployRequest.command,
        help="stream foot positions (LEG_POS) or servo angles through the IK (MOTOR_ANGLE)",
    )
    _add_wire_arguments(parser)
    parser.add_argument(
        "--allow-model-mismatch",
        action="store_true",
        help="replay even if the gait was tuned on another model (warns)",
    )
    parser.add_argument(
        "--assume-stance",
        action="store_true",
        help="ramp from the default stance (0, 0, 105) mm instead of the feet read back"
        " after the stand command",
    )
    parser.add_argument(
        "--calibration",
        metavar="F.json",
        help="this robot's leg geometry and servo zero (from dogzilla-gait fit); default"
        " the assumed ones",
    )
    parser.add_argument(
        "--log",
        metavar="RUN.jsonl",
        help="record every tick (what was sent, the IMU and servo angles read back) for"
        " dogzilla-gait compare; a new file",
    )
    parser.add_argument(
        "--policy",
        metavar="POLICY.npz",
        help="close the loop: a residual policy (export --policy) corrects the gait's feet"
        " every tick from the IMU read through the wire; a command policy (DogzillaCommand-v0,"
        " no GAIT.json) walks --vx/--vy/--yaw-rate or --path, deciding every half cycle",
    )


def _add_wire_arguments(parser: argparse.ArgumentParser) -> None:
    """How frames go over the wire: bytes per frame, MODE byte, battery floor, timeouts."""
    parser.add_argument(
        "--per-byte", action="store_true", help="one byte per frame, like the vendor library"
    )
    parser.add_argument(
        "--write-mode",
        type=lambda s: int(s, 0),
        choices=protocol.WRITE_MODES,
        default=DeployRequest.write_mode,
        help="write MODE byte: 1 (DOGZILLALib, default) or 0 (vendor PDF / XGO library)",
    )
    add(parser, "--min-battery", default=DeployRequest.min_battery_pct)
    parser.add_argument(
        "--link-timeout",
        type=float,
        help="stop when the robot is silent this long, s (default 0.9 period - 5 ms, at least 0.1)",
    )
    add(parser, "--timeout")


def _add_steering_arguments(parser: argparse.ArgumentParser) -> None:
    """The command of a steering table: sideways speed, yaw rate, a path, heading hold."""
    parser.add_argument("--vy", type=float, help="sideways speed, m/s, > 0 left (steering table)")
    parser.add_argument(
        "--yaw-rate", type=float, help="turn rate, rad/s, > 0 left (steering table)"
    )
    parser.add_argument(
        "--path",
        metavar="PATH.json",
        help='a JSON list of segments {"vx", "vy", "yaw_rate", "duration_s"}, played in turn',
    )
    parser.add_argument(
        "--no-heading-hold",
        dest="heading_hold",
        action="store_false",
        help="do not correct the yaw rate from the IMU yaw (steering tables hold the"
        " commanded heading by default)",
    )


def request_of(args: argparse.Namespace) -> DeployRequest:
    """The request ``deploy``'s command line makes (the edge: plain values from here on)."""
    return DeployRequest(
        gait=args.gait or "",
        port=args.port,
        speed_mps=args.speed,
        vy_mps=args.vy,
        wz_radps=args.yaw_rate,
        path=args.path,
        heading_hold=args.heading_hold,
        cycles=args.cycles,
        duration_s=args.duration,
        period_s=args.period,
        dry_run=args.dry_run,
        ramp_s=args.ramp,
        settle_s=args.settle,
        command=args.command,
        per_byte=args.per_byte,
        write_mode=args.write_mode,
        min_battery_pct=args.min_battery,
        allow_model_mismatch=args.allow_model_mismatch,
        link_timeout_s=args.link_timeout,
        timeout_s=args.timeout,
        assume_stance=args.assume_stance,
        calibration=args.calibration,
        log=args.log,
        policy=args.policy,
    )


def run_deploy(args: argparse.Namespace) -> int:
    """Check everything, then replay the gait (or print its frames with --dry-run)."""
    return deploy_gait(request_of(args))


def deploy_gait(request: DeployRequest) -> int:
    """Check everything, then replay the gait (or print its frames with ``dry_run``; with
    ``policy``, run the closed loop instead).

    Returns:
        The exit status: 0, or ``128 + N`` after session-ending signal N.

    Raises:
        DogzillaError: a request, gait, policy or link that is refused (before any byte
            when it can be known then).
    """
    from dogzilla_gait.deploy.command_loop.deploy import (
        deploy_command_policy,
        is_command_policy_file,
    )
    from dogzilla_gait.deploy.replay.plan import plan_replay, require_safe
    from dogzilla_gait.deploy.steering.deploy import asks_steering
    from dogzilla_gait.deploy.wire.frames import DEFAULT_STANCE_MM
    from dogzilla_gait.policies.calibration import load_calibration
    from dogzilla_gait.policies.command_table import CommandTable, load_steering

    calibration = load_calibration(request.calibration) if request.calibration else None
    if request.policy and (not request.gait or is_command_policy_file(request.policy)):
        return deploy_command_policy(request, calibration)
    if not request.gait:
        raise ConfigError(
            "no gait file given", "give GAIT.json, or --policy with a command policy's file"
        )
    gait = load_steering(request.gait)
    if isinstance(gait, CommandTable) or asks_steering(request):
        return _deploy_steered(request, gait, calibration)
    params = _params_at_speed(request, gait)
    period = gait.sample_period_s if request.period_s is None else request.period_s
    if request.policy:
        if request.log:
            raise ConfigError(
                "--log records an open-loop replay; the closed loop does not log its ticks yet",
                "drop --log to run the policy, or drop --policy to log the gait's replay",
            )
        from dogzilla_gait.deploy.closed_loop.loop import deploy_policy

        return deploy_policy(request, gait, params, calibration)

    def make_plan(stance_mm: Any = DEFAULT_STANCE_MM) -> Any:
        plan = plan_replay(
            params,
            period,
            cycles=request.cycles,
            duration_s=request.duration_s,
            ramp_s=request.ramp_s,
            command=request.command,
            stance_mm=stance_mm,
            calibration=calibration,
        )
        require_safe(plan)
        return plan

    plan = make_plan()  # checked before any port is opened
    check_model_hash(
        gait.model_hash,
        request.allow_model_mismatch,
        calibration,
        gait.metadata.get("calibration"),
    )
    print(
        f"gait {request.gait}: {params.gait} {params.shape}, T = {params.period_s:g} s, "
        f"beta = {params.beta:g}, {params.kinematic_speed_mps:.3f} m/s; "
        f"{plan.n_samples} samples every {period * 1000:.1f} ms "
        f"({plan.duration_s:.2f} s with ramps); all within the limits"
    )
    log_budget = _check_replay_budget(request, plan, period)
    if request.dry_run:
        _print_dry_run(request, plan)
        return 0
    return deploy_on_robot(request, make_plan, calibration, log_budget=log_budget)


def _deploy_steered(request: DeployRequest, gait: Any, calibration: Any) -> int:
    """A command schedule (``--vx/--vy/--yaw-rate``, ``--path``): checked, then played."""
    from dogzilla_gait.deploy.steering.deploy import plan_steered

    if request.policy:
        raise ConfigError(
            "--policy runs a forward gait's closed loop; it does not steer",
            "drop --policy, or deploy a version-1 gait with --vx alone",
        )
    steered = plan_steered(request, gait, calibration)
    plan = steered.nominal
    check_model_hash(
        gait.model_hash, request.allow_model_mismatch, calibration, gait.metadata.get("calibration")
    )
    print(
        f"gait {request.gait}: {plan.n_samples} samples every {plan.period_s * 1000:.1f} ms "
        f"({plan.duration_s:.2f} s with ramps); every gait and change within the limits"
    )
    for line in steered.lines:
        print(line)
    log_budget: Optional[Any] = None
    if steered.heading_hold:
        _check_steered_budget(request, plan)
    else:
        log_budget = _check_replay_budget(request, plan, plan.period_s)
    if request.dry_run:
        _print_dry_run(request, plan)
        if steered.heading_hold:
            print("the frames without heading corrections: on the robot the IMU yaw sets them")
        return 0
    return deploy_on_robot(
        request, steered.make_plan, calibration, run=steered.run, log_budget=log_budget
    )


def _check_steered_budget(request: DeployRequest, plan: Any) -> None:
    """Say and check the tick's budget with heading hold: the sample and two yaw reads."""
    from dogzilla_gait.deploy.steering.loop import steered_tick_budget
    from dogzilla_gait.deploy.wire.link_budget import require_fits

    if request.log:
        raise ConfigError(
            "--log records an open-loop replay; heading hold corrects every cycle",
            "add --no-heading-hold to log the run, or drop --log",
        )
    budget = steered_tick_budget(
        plan.frames(request.write_mode, request.per_byte)[0], plan.period_s
    )
    say(budget.summary() + "; the heartbeat reads the IMU yaw")
    say(_link_loss_line(request.link_timeout_s, plan.period_s))
    require_fits(budget)


def _params_at_speed(request: DeployRequest, gait: Any) -> Any:
    """The gait's parameters at ``--speed`` (checked; a note on the table row it picks)."""
    speed = request.speed_mps
    if speed is not None and not (math.isfinite(speed) and speed >= 0):
        raise ParameterError(f"--speed {speed} is not a forward speed", "e.g. --speed 0.1")
    if speed is not None and not gait.per_speed:
        warn(f"{request.gait} has no per-speed table; --speed {speed} ignored")
    params = gait.params_for_speed(speed)
    if speed is not None and gait.per_speed:
        tuned = gait.nearest_row(speed)[0]
        note = f"--speed {speed:g} m/s: the gait tuned for {tuned:.3f} m/s"
        if abs(tuned - speed) > SPEED_MATCH_MPS:
            table = ", ".join(f"{v:.3f}" for v, _ in gait.per_speed)
            warn(f"{note} is the nearest in the table ({table} m/s)")
        else:
            print(note)
    return params


def _check_replay_budget(request: DeployRequest, plan: Any, period: float) -> Optional[Any]:
    """Say and check the tick's link budget (and the log's reads): the log budget or None."""
    from dogzilla_gait.deploy.wire.link_budget import require_fits, tick_budget

    budget = tick_budget(plan.frames(request.write_mode, request.per_byte)[0], period)
    say(budget.summary())  # a reader gone after the first line must not stop the replay
    say(_link_loss_line(request.link_timeout_s, period))
    require_fits(budget)  # a tick that overruns its period cannot keep the schedule
    log_budget: Optional[Any] = None
    if request.log:
        from dogzilla_gait.deploy.replay.log_budget import log_budget as budget_of_log
        from dogzilla_gait.deploy.replay.run_log import check_log_path

        log_budget = budget_of_log(budget)  # refuses reads that do not fit the period
        say(log_budget.summary())
        check_log_path(request.log)  # before the port is opened
    return log_budget


def _print_dry_run(request: DeployRequest, plan: Any) -> None:
    """Print the frames a replay would send, with their times (the port stays closed)."""
    from dogzilla_gait.deploy.replay.plan import dry_run_frames

    frames = dry_run_frames(plan, request.write_mode, request.per_byte)
    for t, frame in frames:
        described = protocol.describe_frame(protocol.parse_frames(frame)[0])
        print(f"{t:8.3f} s  {frame.hex(' ')}  {described}")
    print(f"dry run: {len(frames)} frames (and two heartbeat reads per period), port not opened")
    if not request.assume_stance:
        print(
            "on the robot the ramps start from the feet read back after the stand"
            " command, not from the (0, 0, 105) mm shown here (--assume-stance)"
        )


def _link_loss_line(link_timeout_s: Optional[float], period_s: float) -> str:
    """What a silent robot costs: the silence budget in force and where it comes from."""
    from dogzilla_gait.deploy.replay import loop

    said = "link loss: stop when the robot is silent for"
    if link_timeout_s is not None:
        return f"{said} {1000 * link_timeout_s:.0f} ms (--link-timeout)"
    return (
        f"{said} {1000 * loop.default_link_timeout(period_s):.0f} ms ({loop.LINK_LOSS_PERIODS:g} of"
        f" a period less a {1000 * loop.CONFIRM_S:g} ms read, at least"
        f" {1000 * loop.MIN_LINK_TIMEOUT_S:g} ms; --link-timeout S to change)"
    )
