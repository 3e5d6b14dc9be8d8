"""``dogzilla-gait emulate``: a virtual DOGZILLA (:mod:`dogzilla_gait.emulator`) speaking
the wire protocol on a pty.

Only numpy, :mod:`dogzilla_gait.policies`, deploy's wire and the emulator are imported
here; ``--sim``'s MuJoCo body is built by the CLI and handed in (``sim_body``), so the
command runs on an install without the simulator.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import signal
import threading
import time
from typing import IO, Any, Callable, Dict, Optional, Tuple, cast

from dogzilla_gait.arguments import add
from dogzilla_gait.errors import ArtifactError, ConfigError


def configure_emulate(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``emulate``."""
    from dogzilla_gait.emulator.pty_emulator import FAULT_DIRECTIONS

    parser.add_argument(
        "--pty", action="store_true", help="serve on a pseudo-terminal (the only transport)"
    )
    add(parser, "--sim", "drive the MuJoCo model (needs dogzilla_gait.envs)")
    parser.add_argument(
        "--sim-log",
        metavar="FILE.json",
        help="with --sim: write the sim summary (distance, speed, tilt, falls, the walked"
        " path [t_s, x_m, y_m, yaw_deg] at 20 rows/s and final_yaw_deg) here at exit",
    )
    parser.add_argument(
        "--foot-friction",
        metavar="FL,FR,RL,RR",
        help="with --sim: one sliding friction coefficient per foot (unequal feet pull the"
        " robot off its heading)",
    )
    parser.add_argument(
        "--imu-yaw-drift",
        type=float,
        default=0.0,
        metavar="DEG_PER_S",
        help="with --sim: the reported IMU yaw drifts by this many deg/s, as a real gyro's"
        " (the sim log keeps the true yaw)",
    )
    parser.add_argument(
        "--robot",
        metavar="SPEC.json|random:SEED",
        help="with --sim: the emulated body is a bench robot of its own physics (backlash,"
        " friction, torque-speed line, hidden geometry; docs/bench-robot.md), from a JSON"
        " spec or drawn from the documented ranges",
    )
    parser.add_argument(
        "--calibration",
        metavar="TRUTH.json",
        help="make the emulated robot one of this geometry and servo zero (its firmware IK"
        " and servo angles follow it; clients are not told)",
    )
    parser.add_argument(
        "--lifted",
        action="store_true",
        help="the robot on a stand, legs free (with --sim the base is held in the air)",
    )
    parser.add_argument(
        "--slope-deg",
        type=float,
        default=0.0,
        help="with --sim: pitch the floor by D deg (> 0: walking forward is uphill)",
    )
    parser.add_argument(
        "--payload-g", type=float, default=0.0, help="with --sim: a payload of G grams on the base"
    )
    parser.add_argument(
        "--payload-offset-mm",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="where the payload sits in the base frame, mm (default 30 0 50: a camera mount)",
    )
    parser.add_argument("--battery", type=int, default=80, help="battery charge to report, %%")
    parser.add_argument("--drop", type=float, default=0.0, help="fraction of bytes dropped")
    parser.add_argument("--corrupt", type=float, default=0.0, help="fraction of bytes corrupted")
    parser.add_argument(
        "--fault-on",
        choices=FAULT_DIRECTIONS,
        default="replies",
        help="which direction the faults hit",
    )
    add(parser, "--seed", "seed of the fault generator")
    parser.add_argument("--delay", type=float, default=0.0, help="delay every reply, s")
    parser.add_argument("--silent-after", type=float, help="stop answering after S seconds")
    parser.add_argument("--silent-file", help="stop answering while this file exists")
    parser.add_argument("--close-after", type=float, help="close the pty after S seconds")
    parser.add_argument("--record", help="append one JSON line per received frame to this file")
    parser.add_argument("--duration", type=float, help="exit after S seconds (default: never)")


def run_emulate(args: argparse.Namespace, sim_body: Optional[Callable[[], Any]] = None) -> int:
    """Serve a virtual robot until SIGINT/SIGTERM; SIGUSR1 toggles silence.

    With ``--sim`` the body is the MuJoCo model, made by ``sim_body`` (handed in by the
    command line: deploy imports no simulator); at exit its summary is printed as one line
    and, with ``--sim-log``, written as JSON (atomically; an existing file is refused at
    start, before the pty opens).
    """
    from dogzilla_gait.emulator.pty_emulator import PtyEmulator
    from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla

    if args.sim_log and not args.sim:
        raise ConfigError("--sim-log needs --sim", "add --sim, or drop --sim-log")
    if args.sim_log and os.path.exists(args.sim_log):
        raise ArtifactError(f"{args.sim_log} exists already", "choose another --sim-log path")
    body = _emulated_body(args, sim_body)
    faults = _faults_of(args)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration {args.duration} is not a time", "give seconds > 0")
    record = _open_record(args.record)
    emu = PtyEmulator(VirtualDogzilla(body, battery=args.battery), faults, record_to=record)
    try:
        _serve_until_stopped(emu, args.duration)
    finally:
        if record is not None:
            record.close()
    _print_summary(args, emu, body)
    return 0


def _emulated_body(args: argparse.Namespace, sim_body: Optional[Callable[..., Any]]) -> Any:
    """The virtual robot's body: kinematic, or the simulated one in the world asked for."""
    from dogzilla_gait.emulator.virtual_robot import make_body
    from dogzilla_gait.policies.calibration import load_calibration

    calibration = load_calibration(args.calibration) if args.calibration else None
    world = _sim_world(args)
    if world and not args.sim:
        flags = ", ".join(flag for flag, key in SIM_ONLY_FLAGS if key in world)
        raise ConfigError(f"{flags} need --sim", "add --sim")
    if args.robot is not None:
        _check_bench_options(args)
    if sim_body is not None and world:  # the simulated body of this world
        sim_body = functools.partial(sim_body, **world)
    return make_body(
        "sim" if args.sim else "kinematic", calibration, args.lifted, sim_body=sim_body
    )


# The options of the simulated body only: (flag, the body keyword it sets).
SIM_ONLY_FLAGS = (
    ("--slope-deg", "slope_deg"),
    ("--payload-g", "payload_kg"),
    ("--payload-offset-mm", "payload_offset_mm"),
    ("--foot-friction", "foot_friction"),
    ("--imu-yaw-drift", "imu_yaw_drift_degps"),
    ("--robot", "robot"),
)


def _sim_world(args: argparse.Namespace) -> Dict[str, Any]:
    """The keyword arguments of the simulated body that the options ask for (empty: none)."""
    world: Dict[str, Any] = {}
    if args.slope_deg:
        world["slope_deg"] = args.slope_deg
    if args.payload_g:
        world["payload_kg"] = args.payload_g / 1000.0
    if args.payload_offset_mm is not None:
        world["payload_offset_mm"] = tuple(args.payload_offset_mm)
    if args.foot_friction is not None:
        world["foot_friction"] = parse_foot_friction(args.foot_friction)
    if args.imu_yaw_drift:
        if not math.isfinite(args.imu_yaw_drift):
            raise ConfigError(f"--imu-yaw-drift {args.imu_yaw_drift} is not a rate", "give deg/s")
        world["imu_yaw_drift_degps"] = args.imu_yaw_drift
    if args.robot is not None:
        world["robot"] = args.robot
    return world


def parse_foot_friction(text: str) -> Tuple[float, ...]:
    """``"FL,FR,RL,RR"`` to four numbers (their range is the body's to check).

    Raises:
        ConfigError: not four comma-separated numbers.
    """
    parts = [part.strip() for part in text.split(",")]
    try:
        values = tuple(float(part) for part in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise ConfigError(
            f"--foot-friction {text!r} is not four numbers FL,FR,RL,RR",
            "give e.g. --foot-friction 0.5,1.0,0.5,1.0",
        )
    return values


def _check_bench_options(args: argparse.Namespace) -> None:
    """Refuse what a bench robot defines for itself (its spec holds geometry, servo zero and
    contact) or does not model."""
    clashes = [
        flag
        for flag, given in (
            ("--calibration", args.calibration),
            ("--slope-deg", args.slope_deg),
            ("--payload-g", args.payload_g),
            ("--payload-offset-mm", args.payload_offset_mm is not None),
            ("--foot-friction", args.foot_friction is not None),
        )
        if given
    ]
    if clashes:
        raise ConfigError(
            f"--robot defines its own geometry, servos and contact; {', '.join(clashes)}"
            " cannot be combined with it",
            "put those numbers in the robot spec (docs/bench-robot.md), or drop --robot",
        )


def _faults_of(args: argparse.Namespace) -> Any:
    """The link faults the arguments ask for."""
    from dogzilla_gait.emulator.pty_emulator import Faults

    return Faults(
        drop=args.drop,
        corrupt=args.corrupt,
        apply_to=args.fault_on,
        seed=args.seed,
        delay_s=args.delay,
        silent_after_s=args.silent_after,
        silent_file=args.silent_file,
        close_after_s=args.close_after,
    )


def _open_record(path: Optional[str]) -> Optional[IO[str]]:
    """The ``--record`` file opened for appending (None without one)."""
    if not path:
        return None
    try:
        return open(path, "a", encoding="utf-8")
    except OSError as exc:
        raise ArtifactError(
            f"cannot open --record {path}: {exc.strerror}",
            "give a file in an existing, writable folder",
        ) from None


def _serve_until_stopped(emu: Any, duration: Optional[float]) -> None:
    """Serve the pty until SIGINT/SIGTERM or the duration ends; SIGUSR1 toggles silence."""
    done = threading.Event()

    def _stop(signum: int, frame: Any) -> None:
        done.set()

    def _toggle(signum: int, frame: Any) -> None:
        emu.silent = not emu.silent

    old = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, _toggle)
    try:
        path = emu.start()
        print(f"PTY {path}", flush=True)
        end = None if duration is None else time.monotonic() + duration
        while not done.is_set() and (end is None or time.monotonic() < end):
            done.wait(0.1)
    finally:
        emu.stop()
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _print_summary(args: argparse.Namespace, emu: Any, body: Any) -> None:
    """Print what the link carried and (with ``--sim``) what the body did; ``--sim-log``."""
    stats = emu.parser_stats
    dropped, corrupted = emu.fault_counts
    print(
        f"received {stats.frames} frames ({stats.dropped} rejected), sent {emu.replies} replies;"
        f" faults: {dropped} bytes dropped, {corrupted} corrupted",
        flush=True,
    )
    if args.sim:
        summary: Dict[str, Any] = cast(Any, body).summary()  # SimBody
        print(sim_summary_line(summary), flush=True)
        if args.sim_log:
            from dogzilla_gait.atomic import write_json_atomic

            write_json_atomic(args.sim_log, summary)


def sim_summary_line(summary: Dict[str, Any]) -> str:
    """One line from :meth:`dogzilla_gait.envs.emulated_body.SimBody.summary`."""
    line = (
        f"sim: walked {1000 * summary['distance_x_m']:.1f} mm along x "
        f"({1000 * summary['commanded_distance_x_m']:.1f} mm in {summary['commanded_s']:.2f} s "
        f"of commands, {summary['mean_speed_mps']:.3f} m/s), "
        f"max tilt {summary['max_tilt_deg']:.1f} deg, {summary['falls']} falls, "
        f"{summary['instabilities']} instabilities"
    )
    if summary["skipped_commanded_s"] > 0:
        line += (
            f"; {summary['skipped_commanded_s']:.3f} s not simulated (the physics fell "
            "behind the clock)"
        )
    return line
