"""``dogzilla-gait calibrate``: the command for every mode (kinematics, stand, floor).

Confirms the robot's situation (lifted, or standing), checks the output folder, opens
the robot, runs the session (:mod:`~dogzilla_gait.deploy.calibration.kinematic_session`
for the kinematic grid, :mod:`~dogzilla_gait.deploy.calibration.servo_session` for servo
excitation) into its log, and stops and stands the robot on every way out.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import IO, Any, Callable, Dict

import numpy as np

from dogzilla_gait.deploy.calibration.kinematic_session import (
    DEFAULT_GRID,
    DEFAULT_MIN_BATTERY,
    DEFAULT_SETTLE_READS,
    DEFAULT_SETTLE_TIMEOUT_S,
    DEFAULT_STEP_MM,
    DEFAULT_STEP_PERIOD_S,
    KinematicPlan,
    plan_kinematics,
    run_kinematics,
    utc_now,
)
from dogzilla_gait.deploy.calibration.servo_session import (
    DEFAULT_CHIRP_S,
    DEFAULT_COMMAND_PERIOD_S,
    DEFAULT_FREQUENCIES_HZ,
)
from dogzilla_gait.deploy.log_schemas import KINEMATICS_LOG, SERVO_LOG
from dogzilla_gait.errors import ArtifactError, ConfigError, LinkError, SafetyError
from dogzilla_gait.policies.kinematics import JOINT_NAMES, LEG_LIMIT_MM, LEG_NAMES, MOTOR_LIMIT_DEG


# ---------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------
def configure_calibrate(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``calibrate``."""
    parser.add_argument(
        "--kinematics",
        action="store_true",
        help="log foot commands and servo read-backs to identify leg geometry and servo zero"
        " (robot lifted)",
    )
    parser.add_argument(
        "--stand",
        action="store_true",
        help="excite the servos of a robot lifted onto a stand (legs free), for fit",
    )
    parser.add_argument(
        "--floor",
        action="store_true",
        help="excite the servos of a robot standing on the floor (small amplitudes), for fit",
    )
    parser.add_argument("--port", help="serial port or pyserial URL (robot: /dev/ttyAMA0)")
    parser.add_argument("--out", metavar="DIR", help="folder for the log (created)")
    parser.add_argument(
        "--yes", action="store_true", help="the robot is in the chosen mode: do not ask"
    )
    parser.add_argument("--dry-run", action="store_true", help="print the plan, send nothing")
    parser.add_argument(
        "--grid",
        type=int,
        nargs=3,
        default=list(DEFAULT_GRID),
        metavar=("NX", "NY", "NZ"),
        help="grid points along x, y, z inside LEG_LIMIT (default 4 3 4)",
    )
    parser.add_argument("--step", type=float, default=DEFAULT_STEP_MM, help="longest ramp step, mm")
    parser.add_argument(
        "--step-period",
        type=float,
        default=DEFAULT_STEP_PERIOD_S,
        help="time between ramp steps, s",
    )
    parser.add_argument(
        "--settle-reads",
        type=int,
        default=DEFAULT_SETTLE_READS,
        help="identical read-backs in a row that count as settled",
    )
    parser.add_argument(
        "--settle-timeout", type=float, default=DEFAULT_SETTLE_TIMEOUT_S, help="longest hold, s"
    )
    parser.add_argument(
        "--min-battery", type=int, default=DEFAULT_MIN_BATTERY, help="refuse below this, %%"
    )
    parser.add_argument("--timeout", type=float, default=0.5, help="read timeout, s")
    servo = parser.add_argument_group("servo sessions (--stand, --floor)")
    servo.add_argument(
        "--joints", nargs="+", default=list(JOINT_NAMES), choices=JOINT_NAMES,
        help="joint kinds to excite (default all three)",
    )  # fmt: skip
    servo.add_argument(
        "--amplitudes", type=float, nargs="+", metavar="RAD",
        help="step and sine amplitudes, rad (default --stand 0.1 0.2 0.4, --floor 0.03 0.06 0.1;"
        " capped at 0.4 and 0.1)",
    )  # fmt: skip
    servo.add_argument(
        "--frequencies", type=float, nargs="*", default=list(DEFAULT_FREQUENCIES_HZ),
        metavar="HZ", help="sine frequencies, Hz (default 0.5 1 2 4)",
    )  # fmt: skip
    servo.add_argument(
        "--chirp", type=float, default=DEFAULT_CHIRP_S, metavar="S",
        help="duration of the 0.5-4 Hz chirp, s (0: none)",
    )  # fmt: skip
    servo.add_argument(
        "--command-period", type=float, default=DEFAULT_COMMAND_PERIOD_S, metavar="S",
        help="time between motor-angle writes, s (read-backs fill the time between)",
    )  # fmt: skip
    servo.add_argument(
        "--calibration", metavar="F",
        help="the robot's calibration file (its servo zero gives the stand pose)",
    )  # fmt: skip


# What each mode asks of the robot's situation: (question, how to put it there).
_SITUATIONS = {
    "lifted": (
        "Is the robot lifted onto a stand, all four legs free to move?",
        "lift the robot onto a stand with its legs free",
    ),
    "floor": (
        "Is the robot standing on a flat floor, nothing within half a metre?",
        "stand the robot on a flat floor with room around it",
    ),
}


def _confirm(assume_yes: bool, situation: str = "lifted") -> str:
    """How the user confirmed the robot's situation (``"--yes"`` or ``"prompt"``)."""
    question, how = _SITUATIONS[situation]
    if assume_yes:
        return "--yes"
    if not sys.stdin.isatty():
        raise SafetyError(
            f"cannot ask whether the robot is {situation} (no terminal), nothing was sent",
            f"{how}, then pass --yes",
        )
    answer = input(f"{question} [y/N] ")
    if answer.strip().lower() not in ("y", "yes"):
        raise SafetyError(
            f"the robot is not {situation}, nothing was sent", f"{how}, then run again"
        )
    return "prompt"


def run_calibrate(args: argparse.Namespace) -> int:
    """Plan, check, confirm, then log the session (or print the plan with --dry-run)."""
    chosen = [name for name in ("kinematics", "stand", "floor") if getattr(args, name)]
    if len(chosen) != 1:
        raise ConfigError(
            "choose one thing to calibrate" + (f", not {' and '.join(chosen)}" if chosen else ""),
            "pass --kinematics (leg geometry and servo zero), --stand (servos, robot lifted) "
            "or --floor (servos, robot standing)",
        )
    if not args.kinematics:
        return _run_servo_calibration(args, chosen[0])
    plan = plan_kinematics(
        args.grid,
        args.step,
        args.step_period,
        args.settle_reads,
        settle_timeout_s=args.settle_timeout,
    )
    print(
        f"kinematic calibration: {plan.n_poses} poses ({' x '.join(str(n) for n in args.grid)}"
        f" grid per leg inside LEG_LIMIT), {plan.n_samples} foot-position writes, "
        f"{plan.min_duration_s:.1f}-{plan.max_duration_s:.1f} s; all within LEG_LIMIT"
    )
    if args.dry_run:
        for index, pose in enumerate(plan.poses_mm):
            feet = "  ".join(
                f"{n} ({x:5.1f}, {y:5.1f}, {z:5.1f})" for n, (x, y, z) in zip(LEG_NAMES, pose)
            )
            print(f"pose {index:3d}: {feet} mm, {len(plan.ramps_mm[index])} ramp steps")
        print("dry run: nothing sent, port not opened")
        return 0
    out = _check_out(args, KINEMATICS_LOG.file_name)
    how = _confirm(args.yes, "lifted")
    return _calibrate_on_robot(args, plan, out, how)


def _check_out(args: argparse.Namespace, log_name: str) -> Path:
    """The log folder, checked before anything is sent."""
    if not args.port:
        raise LinkError("no --port given", "pass --port /dev/ttyAMA0 (or --dry-run)")
    if not args.out:
        raise ConfigError("no --out given", "pass --out DIR, a folder for the log")
    out = Path(args.out)
    final = out / log_name
    if final.exists():
        raise ArtifactError(f"{final} exists already", "choose another --out folder")
    return out


def _calibrate_on_robot(args: argparse.Namespace, plan: KinematicPlan, out: Path, how: str) -> int:
    header = {
        "type": "header",
        "schema_version": KINEMATICS_LOG.version,
        "kind": KINEMATICS_LOG.kind,
        "created": utc_now(),
        "port": args.port,
        "lifted_confirmed_by": how,
        "plan": dict(plan.describe(), grid=list(args.grid), step_mm=args.step),
        "legs": list(LEG_NAMES),
        "units": {"feet": "mm, leg frame", "servo": "deg, joint order shoulder thigh calf"},
        "leg_limit_mm": LEG_LIMIT_MM.tolist(),
        "motor_limit_deg": MOTOR_LIMIT_DEG.tolist(),
    }

    def session(dog: Any, log: IO[str]) -> Dict[str, Any]:
        return run_kinematics(
            dog,
            plan,
            log,
            header,
            on_pose=lambda i, r: print(
                f"pose {i + 1}/{plan.n_poses}: "
                + ("settled" if r["settled"] else "NOT settled")
                + f" after {r['reads']} reads",
                flush=True,
            ),
        )

    end = _logged_session(args, out, KINEMATICS_LOG.file_name, session)
    log = out / KINEMATICS_LOG.file_name
    print(
        f"logged {end['poses']} poses in {end['duration_s']:.1f} s to {log}; "
        f"next: dogzilla-gait fit {out} --out calibration.json",
        flush=True,
    )
    return 0


def _logged_session(
    args: argparse.Namespace,
    out: Path,
    log_name: str,
    session: Callable[[Any, IO[str]], Dict[str, Any]],
) -> Dict[str, Any]:
    """Open the driver, check the battery, run ``session`` into ``out/log_name``.

    The log is written to a ``.part`` file renamed when the session returns; a session
    that did not complete leaves nothing behind (and no folder it created). The driver
    sends stop and stand on every way out.
    """
    from dogzilla_gait.deploy.wire.driver import Dogzilla

    created = not out.exists()
    part = out / (log_name + ".part")
    with Dogzilla(args.port, timeout_s=args.timeout) as dog:
        battery = dog.read_battery()
        if battery < args.min_battery:
            raise SafetyError(
                f"battery at {battery} %, below the {args.min_battery} % minimum",
                "charge the robot (or lower --min-battery)",
            )
        print(f"robot on {args.port}: battery {battery} %; logging to {out / log_name}", flush=True)
        out.mkdir(parents=True, exist_ok=True)
        try:
            with open(part, "w", encoding="utf-8") as log:
                end = session(dog, log)
            os.replace(part, out / log_name)
        except BaseException:
            # A session that did not complete leaves nothing behind (fit needs it whole).
            if part.exists():
                part.unlink()
            if created and out.exists() and not any(out.iterdir()):
                out.rmdir()
            raise
    return end


def _run_servo_calibration(args: argparse.Namespace, mode: str) -> int:
    """``--stand`` / ``--floor``: plan (checked), print it, confirm, log the session."""
    from dogzilla_gait.deploy.calibration import servo_session
    from dogzilla_gait.deploy.wire.firmware import stand_servo_deg
    from dogzilla_gait.policies.calibration import load_calibration

    calibration = load_calibration(args.calibration) if args.calibration else None
    plan = servo_session.plan_servos(
        mode,
        stand_servo_deg(calibration),
        args.joints,
        args.amplitudes,
        args.frequencies,
        args.chirp,
        args.command_period,
    )
    cap = servo_session.MODE_CAP_RAD[mode]
    print(
        f"servo calibration --{mode}: {len(plan.segments)} segments of {', '.join(plan.joints)}"
        f" around the stand pose {plan.stand_deg.tolist()} deg, {plan.n_rows} motor-angle writes"
        f" every {plan.command_period_s * 1000:g} ms, {plan.duration_s:.1f} s (+ about 1.5 s of"
        f" ramps and the settle hold); amplitudes capped at {cap:g} rad and MOTOR_LIMIT -"
        f" {servo_session.LIMIT_MARGIN_DEG:g} deg"
    )
    if args.dry_run:
        for index, seg in enumerate(plan.segments):
            d = seg.describe(plan.command_period_s)
            rows = plan.servo_deg[seg.start : seg.stop]
            swing = np.abs(rows - plan.stand_deg).max(axis=(0, 1))
            print(
                f"segment {index:2d}: {seg.kind:5s} {seg.amplitude_rad:.3f} rad"
                + (f" {seg.frequency_hz:g} Hz" if seg.kind != "step" else "")
                + f", {d['start_s']:6.2f}-{d['start_s'] + d['duration_s']:6.2f} s, largest swing "
                + " ".join(f"{n} {v:.1f}" for n, v in zip(JOINT_NAMES, swing))
                + " deg"
            )
        print("dry run: nothing sent, port not opened")
        return 0
    out = _check_out(args, SERVO_LOG.file_name)
    how = _confirm(args.yes, "lifted" if mode == "stand" else "floor")
    header = {
        "type": "header",
        "schema_version": SERVO_LOG.version,
        "kind": SERVO_LOG.kind,
        "created": utc_now(),
        "port": args.port,
        "mode": mode,
        "mode_confirmed_by": how,
        "calibration": args.calibration,
        "plan": plan.describe(),
        "legs": list(LEG_NAMES),
        "units": {"servo": "deg, LEGS order, joint order shoulder thigh calf", "t": "s, monotonic"},
        "motor_limit_deg": MOTOR_LIMIT_DEG.tolist(),
        "mode_cap_rad": cap,
    }

    def session(dog: Any, log: IO[str]) -> Dict[str, Any]:
        return servo_session.run_servos(
            dog,
            plan,
            log,
            header,
            on_segment=lambda i: print(f"segment {i + 1}/{len(plan.segments)} done", flush=True),
        )

    end = _logged_session(args, out, SERVO_LOG.file_name, session)
    print(
        f"logged {end['segments']} segments, {end['reads']} read-backs in "
        f"{end['duration_s']:.1f} s to {out / SERVO_LOG.file_name}; "
        f"next: dogzilla-gait fit {out} --out calibration.json",
        flush=True,
    )
    return 0
