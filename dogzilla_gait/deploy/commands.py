"""``dogzilla-gait deploy``: replay a gait (or run a policy) on the robot.

Only numpy, pyserial and :mod:`dogzilla_gait.policies` are imported: it runs on the
robot's Raspberry Pi without MuJoCo, gymnasium or torch (``emulate`` is its neighbour,
:mod:`dogzilla_gait.deploy.emulate_command`).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from typing import IO, Any, Callable, Optional

from dogzilla_gait.arguments import add
from dogzilla_gait.deploy import protocol as P
from dogzilla_gait.errors import ArtifactError, ConfigError, LinkError, ParameterError, SafetyError

DEFAULT_MIN_BATTERY = 20  # %; the robot itself lies down below 9 %


SPEED_MATCH_MPS = 0.025  # a --speed farther than this from every table row is warned about


def _warn(message: str) -> None:
    print(f"dogzilla-gait: warning: {message}", file=sys.stderr)


# ---------------------------------------------------------------------------------------
# deploy
# ---------------------------------------------------------------------------------------
def configure_deploy(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``deploy``."""
    parser.add_argument("gait", metavar="GAIT.json", help="gait file to replay")
    add(parser, "--port")
    parser.add_argument("--speed", type=float, help="target speed, m/s (picks from per_speed)")
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--cycles", type=float, help="gait cycles to play (default 1)")
    length.add_argument("--duration", type=float, help="gait time to play, s")
    parser.add_argument(
        "--period", type=float, help="sample period, s (default: the gait file's, thesis 0.034)"
    )
    add(parser, "--dry-run", "print the frames, do not open the port")
    parser.add_argument("--ramp", type=float, default=1.0, help="ramp in/out duration, s")
    parser.add_argument("--settle", type=float, default=1.0, help="wait after the stand command, s")
    parser.add_argument(
        "--command",
        choices=("feet", "motors"),
        default="feet",
        help="stream foot positions (LEG_POS) or servo angles through the IK (MOTOR_ANGLE)",
    )
    parser.add_argument(
        "--per-byte", action="store_true", help="one byte per frame, like the vendor library"
    )
    parser.add_argument(
        "--write-mode",
        type=lambda s: int(s, 0),
        choices=P.WRITE_MODES,
        default=P.MODE_WRITE,
        help="write MODE byte: 1 (DOGZILLALib, default) or 0 (vendor PDF / XGO library)",
    )
    add(parser, "--min-battery", default=DEFAULT_MIN_BATTERY)
    parser.add_argument(
        "--allow-model-mismatch",
        action="store_true",
        help="replay even if the gait was tuned on another model (warns)",
    )
    parser.add_argument(
        "--link-timeout",
        type=float,
        help="stop when the robot is silent this long, s (default 0.9 period - 5 ms, at least 0.1)",
    )
    add(parser, "--timeout")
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
        " every tick from the IMU read through the wire",
    )


def _check_model_hash(
    gait_hash: Optional[str], allow: bool, calibration: Any = None, tuned_for: Any = None
) -> None:
    """The gait's model hash against this robot's model (``--calibration``'s, else the
    nominal one); ``tuned_for`` is the calibration file the gait names, if any."""
    from dogzilla_gait.policies.gait_file import model_hash

    if gait_hash is None:
        _warn("the gait file has no model hash (not tuned on a model): not checked")
        return
    tuned = f" (calibration {tuned_for})" if tuned_for else ""
    mine = " for --calibration" if calibration is not None else ""
    try:
        current: Optional[str] = (
            model_hash() if calibration is None else model_hash(calibration=calibration)
        )
    except ArtifactError as exc:
        current = None
        problem = f"cannot compute this install's model hash ({exc.cause})"
    else:
        problem = (
            f"the gait was tuned on model {gait_hash}{tuned}, this install has {current}{mine}"
        )
    if current == gait_hash:
        return
    if allow:
        _warn(problem + "; replaying anyway (--allow-model-mismatch)")
        return
    raise ArtifactError(
        problem,
        "pass the --calibration the gait was tuned on, re-export the gait for this model, or"
        " pass --allow-model-mismatch",
    )


def run_deploy(args: argparse.Namespace) -> int:
    """Check everything, then replay the gait (or print its frames with --dry-run)."""
    from dogzilla_gait.deploy.link_budget import require_fits, tick_budget
    from dogzilla_gait.deploy.plan import (
        DEFAULT_STANCE_MM,
        dry_run_frames,
        plan_replay,
        require_safe,
    )
    from dogzilla_gait.policies.calibration import load_calibration
    from dogzilla_gait.policies.gait_file import load_gait_file

    calibration = load_calibration(args.calibration) if args.calibration else None
    gait = load_gait_file(args.gait)
    if args.speed is not None and not (math.isfinite(args.speed) and args.speed >= 0):
        raise ParameterError(f"--speed {args.speed} is not a forward speed", "e.g. --speed 0.1")
    if args.speed is not None and not gait.per_speed:
        _warn(f"{args.gait} has no per-speed table; --speed {args.speed} ignored")
    params = gait.params_for_speed(args.speed)
    if args.speed is not None and gait.per_speed:
        tuned = gait.nearest_row(args.speed)[0]
        note = f"--speed {args.speed:g} m/s: the gait tuned for {tuned:.3f} m/s"
        if abs(tuned - args.speed) > SPEED_MATCH_MPS:
            table = ", ".join(f"{v:.3f}" for v, _ in gait.per_speed)
            _warn(f"{note} is the nearest in the table ({table} m/s)")
        else:
            print(note)
    period = gait.sample_period_s if args.period is None else args.period
    if args.policy:
        if args.log:
            raise ConfigError(
                "--log records an open-loop replay; the closed loop does not log its ticks yet",
                "drop --log to run the policy, or drop --policy to log the gait's replay",
            )
        from dogzilla_gait.deploy.closed_loop import deploy_policy

        return deploy_policy(args, gait, params, calibration)

    def make_plan(stance_mm: Any = DEFAULT_STANCE_MM) -> Any:
        plan = plan_replay(
            params,
            period,
            cycles=args.cycles,
            duration_s=args.duration,
            ramp_s=args.ramp,
            command=args.command,
            stance_mm=stance_mm,
            calibration=calibration,
        )
        require_safe(plan)
        return plan

    plan = make_plan()  # checked before any port is opened
    _check_model_hash(
        gait.model_hash, args.allow_model_mismatch, calibration, gait.metadata.get("calibration")
    )
    print(
        f"gait {args.gait}: {params.gait} {params.shape}, T = {params.period_s:g} s, "
        f"beta = {params.beta:g}, {params.kinematic_speed_mps:.3f} m/s; "
        f"{plan.n_samples} samples every {period * 1000:.1f} ms "
        f"({plan.duration_s:.2f} s with ramps); all within the limits"
    )
    budget = tick_budget(plan.frames(args.write_mode, args.per_byte)[0], period)
    _say(budget.summary())  # a reader gone after the first line must not stop the replay
    _say(_link_loss_line(args.link_timeout, period))
    require_fits(budget)  # a tick that overruns its period cannot keep the schedule
    if getattr(args, "log", None):
        from dogzilla_gait.deploy.log_budget import log_budget
        from dogzilla_gait.deploy.run_log import check_log_path

        args.log_budget = log_budget(budget)  # refuses reads that do not fit the period
        _say(args.log_budget.summary())
        check_log_path(args.log)  # before the port is opened
    if args.dry_run:
        frames = dry_run_frames(plan, args.write_mode, args.per_byte)
        for t, frame in frames:
            print(f"{t:8.3f} s  {frame.hex(' ')}  {P.describe_frame(P.parse_frames(frame)[0])}")
        print(
            f"dry run: {len(frames)} frames (and two heartbeat reads per period), port not opened"
        )
        if not args.assume_stance:
            print(
                "on the robot the ramps start from the feet read back after the stand"
                " command, not from the (0, 0, 105) mm shown here (--assume-stance)"
            )
        return 0
    if not args.port:
        raise LinkError("no --port given", "pass --port /dev/ttyAMA0 (or --dry-run)")
    return _deploy_on_robot(args, make_plan, calibration)


def _say(text: str, stream: Optional[IO[str]] = None) -> None:
    """Print one line; a terminal that has gone (hang-up, closed pipe) is not an error.

    After a hang-up every write to the terminal fails (EIO), after ``| head`` every write to
    the pipe (EPIPE): the replay goes on or has stopped the robot already, so the rest of
    that stream's output goes to /dev/null instead of a traceback.
    """
    out = sys.stdout if stream is None else stream
    try:
        print(text, file=out, flush=True)
    except OSError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, out.fileno())  # also the flush at exit must not fail
        except (OSError, ValueError):
            pass
        os.close(devnull)


def _link_loss_line(link_timeout_s: Optional[float], period_s: float) -> str:
    """What a silent robot costs: the silence budget in force and where it comes from."""
    from dogzilla_gait.deploy import replay as R

    said = "link loss: stop when the robot is silent for"
    if link_timeout_s is not None:
        return f"{said} {1000 * link_timeout_s:.0f} ms (--link-timeout)"
    return (
        f"{said} {1000 * R.default_link_timeout(period_s):.0f} ms ({R.LINK_LOSS_PERIODS:g} of"
        f" a period less a {1000 * R.CONFIRM_S:g} ms read, at least"
        f" {1000 * R.MIN_LINK_TIMEOUT_S:g} ms; --link-timeout S to change)"
    )


def _deploy_on_robot(
    args: argparse.Namespace,
    make_plan: Callable[..., Any],
    calibration: Any = None,
    run: Optional[Callable[..., Any]] = None,
) -> int:
    from dogzilla_gait.deploy.driver import Dogzilla
    from dogzilla_gait.deploy.portlock import describe, is_device_path, other_users
    from dogzilla_gait.deploy.session import SessionEnded, session_signals, signal_text

    # restore_signals=False: after the first session-ending signal (or the end), a second
    # Ctrl-C is only recorded, so the way out is never interrupted by a traceback.
    dog = Dogzilla(
        args.port,
        timeout_s=args.timeout,
        write_mode=args.write_mode,
        per_byte=args.per_byte,
        restore_signals=False,
        calibration=calibration,
    )
    if is_device_path(args.port) and not args.port.startswith("/dev/pts/"):
        others = other_users(args.port)  # programs that opened it without any lock
        if others:
            users = ", ".join(describe(pid) for pid in others[:3])
            _warn(f"{args.port} is also open in {users}; if it writes to the robot, stop it")
    if dog.lock is not None and dog.lock.note:
        _warn(f"{dog.lock.note}: the port is locked with flock only")
    report = None
    try:
        with dog:
            report = _replay_session(dog, args, make_plan, calibration, run)
    except SessionEnded:
        pass  # reported below, as when a signal came while stop and stand were sent
    finally:
        ended = dog.ended_by
        if ended is None:  # no signal: give the caller its handlers back
            dog.restore_signal_handlers()
    if ended is not None:
        _say(report.summary() if report is not None else _exit_stop_line(dog), sys.stderr)
        _say(f"dogzilla-gait: stopped by {signal_text(ended)}", sys.stderr)
        # Python restores the default handlers while it shuts down, and a Ctrl-C then
        # kills the process; ignored signals stay ignored, so the exit status stays 128 + N.
        for sig in session_signals():
            signal.signal(sig, signal.SIG_IGN)
        return 128 + ended
    assert report is not None
    _say(report.summary())
    if not report.completed:
        fix = "check the robot and the link, then run again"
        if report.paused:
            fix = "keep deploy running in the foreground (no Ctrl-Z) on an idle Pi, then run again"
        raise LinkError(f"replay stopped early: {report.reason}; {report.stop_message}", fix)
    return 0


def _exit_stop_line(dog: Any) -> str:
    """What the last stop did (the replay's or the driver's exit path), one line."""
    stop = dog.last_stop
    return stop.message if stop is not None else "stop and stand NOT sent (nothing moved)"


def _replay_session(
    dog: Any,
    args: argparse.Namespace,
    make_plan: Callable[..., Any],
    calibration: Any = None,
    run: Optional[Callable[..., Any]] = None,
) -> Any:
    """Battery, stand, the stance read back, the replay (or ``run``, the closed loop, with
    the same arguments): everything on an open port."""
    import numpy as np

    from dogzilla_gait.deploy.plan import DEFAULT_STANCE_MM, measured_stance
    from dogzilla_gait.deploy.replay import run_replay

    battery = dog.read_battery()
    if battery < args.min_battery:
        raise SafetyError(
            f"battery at {battery} %, below the {args.min_battery} % minimum",
            "charge the robot (or lower --min-battery)",
        )
    _say(f"robot on {args.port}: battery {battery} %")
    stand_t = time.monotonic()
    dog.stand()
    time.sleep(max(0.0, args.settle))
    if args.assume_stance:
        plan = make_plan()
    else:  # ramp from where the feet are, not from where they should be
        stance = measured_stance(dog.read_motor_angles(), calibration=calibration)
        off = np.linalg.norm(stance - np.asarray(DEFAULT_STANCE_MM), axis=-1).max()
        plan = make_plan(stance)
        _say(f"standing: feet within {off:.1f} mm of the default stance")
    if getattr(args, "log", None):
        from dogzilla_gait.deploy.run_log import logged_replay, run_header

        header = run_header(dog, args, plan, battery=battery, stand_t=stand_t)
        return logged_replay(
            dog,
            plan,
            args.log,
            header,
            args.log_budget,
            run_replay,
            link_timeout_s=args.link_timeout,
        )
    return (run or run_replay)(dog, plan, link_timeout_s=args.link_timeout)
