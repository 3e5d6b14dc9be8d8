"""The session on an open port, which the replay and the closed loop share.

:func:`deploy_on_robot` opens the port, checks the battery, stands the robot, reads back
where its feet are, plans from there and runs the replay (or the closed loop, handed in
as ``run``), then reports how it ended: stop and stand are sent on every way out, and a
session-ending signal leaves with ``128 + N``. The replay and the closed loop share it;
:func:`check_model_hash`, :func:`say` and :func:`warn` are their common checks and output.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from typing import IO, Any, Callable, Optional

from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.errors import ArtifactError, LinkError, SafetyError


def warn(message: str) -> None:
    """One warning line on stderr."""
    print(f"dogzilla-gait: warning: {message}", file=sys.stderr)


def say(text: str, stream: Optional[IO[str]] = None) -> None:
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


def check_model_hash(
    gait_hash: Optional[str], allow: bool, calibration: Any = None, tuned_for: Any = None
) -> None:
    """The gait's model hash against this robot's model (``--calibration``'s, else the
    nominal one); ``tuned_for`` is the calibration file the gait names, if any."""
    from dogzilla_gait.policies.gait_file import model_hash

    if gait_hash is None:
        warn("the gait file has no model hash (not tuned on a model): not checked")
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
        warn(problem + "; replaying anyway (--allow-model-mismatch)")
        return
    raise ArtifactError(
        problem,
        "pass the --calibration the gait was tuned on, re-export the gait for this model, or"
        " pass --allow-model-mismatch",
    )


def deploy_on_robot(
    request: DeployRequest,
    make_plan: Callable[..., Any],
    calibration: Any = None,
    run: Optional[Callable[..., Any]] = None,
    log_budget: Any = None,
) -> int:
    """Open the port, run the session (:func:`replay_session`), report how it ended.

    Args:
        request: what was asked (``request.port`` is opened).
        make_plan: the plan from a stance (feet, mm; default the default stance).
        calibration: this robot's calibration (None: the assumed one).
        run: runs the plan on the driver (default
            :func:`~dogzilla_gait.deploy.replay.loop.run_replay`; the closed loop's).
        log_budget: the ``--log`` reads' budget (with ``request.log``).

    Returns:
        0, or ``128 + N`` after session-ending signal N (stop and stand sent).

    Raises:
        LinkError: the replay stopped early (link loss, deploy paused).
    """
    from dogzilla_gait.deploy.wire.driver import Dogzilla
    from dogzilla_gait.deploy.wire.portlock import describe, is_device_path, other_users
    from dogzilla_gait.deploy.wire.session import SessionEnded, session_signals, signal_text

    if not request.port:
        raise LinkError("no --port given", "pass --port /dev/ttyAMA0 (or --dry-run)")
    port = request.port
    # restore_signals=False: after the first session-ending signal (or the end), a second
    # Ctrl-C is only recorded, so the way out is never interrupted by a traceback.
    dog = Dogzilla(
        port,
        timeout_s=request.timeout_s,
        write_mode=request.write_mode,
        per_byte=request.per_byte,
        restore_signals=False,
        calibration=calibration,
    )
    if is_device_path(port) and not port.startswith("/dev/pts/"):
        others = other_users(port)  # programs that opened it without any lock
        if others:
            users = ", ".join(describe(pid) for pid in others[:3])
            warn(f"{port} is also open in {users}; if it writes to the robot, stop it")
    if dog.lock is not None and dog.lock.note:
        warn(f"{dog.lock.note}: the port is locked with flock only")
    report = None
    try:
        with dog:
            report = replay_session(dog, request, make_plan, calibration, run, log_budget)
    except SessionEnded:
        pass  # reported below, as when a signal came while stop and stand were sent
    finally:
        ended = dog.ended_by
        if ended is None:  # no signal: give the caller its handlers back
            dog.restore_signal_handlers()
    if ended is not None:
        say(report.summary() if report is not None else exit_stop_line(dog), sys.stderr)
        say(f"dogzilla-gait: stopped by {signal_text(ended)}", sys.stderr)
        # Python restores the default handlers while it shuts down, and a Ctrl-C then
        # kills the process; ignored signals stay ignored, so the exit status stays 128 + N.
        for sig in session_signals():
            signal.signal(sig, signal.SIG_IGN)
        return 128 + ended
    assert report is not None
    say(report.summary())
    if not report.completed:
        fix = "check the robot and the link, then run again"
        if report.paused:
            fix = "keep deploy running in the foreground (no Ctrl-Z) on an idle Pi, then run again"
        raise LinkError(f"replay stopped early: {report.reason}; {report.stop_message}", fix)
    return 0


def exit_stop_line(dog: Any) -> str:
    """What the last stop did (the replay's or the driver's exit path), one line."""
    stop = dog.last_stop
    return stop.message if stop is not None else "stop and stand NOT sent (nothing moved)"


def replay_session(
    dog: Any,
    request: DeployRequest,
    make_plan: Callable[..., Any],
    calibration: Any = None,
    run: Optional[Callable[..., Any]] = None,
    log_budget: Any = None,
) -> Any:
    """Battery, stand, the stance read back, the replay (or ``run``, the closed loop, with
    the same arguments): everything on an open port."""
    import numpy as np

    from dogzilla_gait.deploy.replay.loop import run_replay
    from dogzilla_gait.deploy.replay.plan import measured_stance
    from dogzilla_gait.deploy.wire.frames import DEFAULT_STANCE_MM

    battery = dog.read_battery()
    if battery < request.min_battery_pct:
        raise SafetyError(
            f"battery at {battery} %, below the {request.min_battery_pct} % minimum",
            "charge the robot (or lower --min-battery)",
        )
    say(f"robot on {request.port}: battery {battery} %")
    stand_t = time.monotonic()
    dog.stand()
    time.sleep(max(0.0, request.settle_s))
    if request.assume_stance:
        plan = make_plan()
    else:  # ramp from where the feet are, not from where they should be
        stance = measured_stance(dog.read_motor_angles(), calibration=calibration)
        off = np.linalg.norm(stance - np.asarray(DEFAULT_STANCE_MM), axis=-1).max()
        plan = make_plan(stance)
        say(f"standing: feet within {off:.1f} mm of the default stance")
    if request.log:
        from dogzilla_gait.deploy.replay.run_log import logged_replay, run_header

        header = run_header(dog, request, plan, battery=battery, stand_t=stand_t)
        return logged_replay(
            dog,
            plan,
            request.log,
            header,
            log_budget,
            run_replay,
            link_timeout_s=request.link_timeout_s,
        )
    return (run or run_replay)(dog, plan, link_timeout_s=request.link_timeout_s)
