"""``dogzilla-gait fit``: a calibration file from the logs of ``dogzilla-gait calibrate``.

The log folders say what they hold: kinematic logs (``calibrate --kinematics``) give the
file's ``kinematics`` section (:mod:`dogzilla_gait.identify.kinematics`), servo logs
(``calibrate --stand`` or ``--floor``) its ``servos`` section
(:mod:`dogzilla_gait.identify.servos`, replayed on the geometry of ``--out``'s kinematics
section if it has one). The section is merged into ``--out`` atomically: other sections
of an existing file are kept.

``bench kinematics`` and ``bench servos`` share fit's fitters: they fit hidden truths from
simulated sessions, or from calibrate's sessions on a pty emulator of each truth
(:mod:`dogzilla_gait.identify.recovery`), and print what was found.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

from dogzilla_gait.arguments import add, require_positive


def configure_fit(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``fit``."""
    parser.add_argument("logs", nargs="+", metavar="DIR", help="folders calibrate wrote")
    parser.add_argument(
        "--out", required=True, metavar="calibration.json", help="calibration file (merged)"
    )
    parser.add_argument(
        "--max-rms-steps",
        type=float,
        help="refuse a fit whose residual RMS exceeds this many read-back byte steps"
        " (default 1.0; the byte rounding alone gives 0.29)",
    )
    servo = parser.add_argument_group("servo logs (calibrate --stand, --floor)")
    servo.add_argument(
        "--report", metavar="DIR", help="write measured vs simulated traces (PNG) and fit.json"
    )
    servo.add_argument(
        "--sharing", choices=("shared", "per-kind"), default="shared",
        help="one parameter set for all joints, or one per joint kind (default shared)",
    )  # fmt: skip
    servo.add_argument(
        "--generations", type=int, default=50, help="CMA-ES generations per restart (default 50)"
    )
    servo.add_argument(
        "--population",
        type=int,
        default=10,
        help="CMA-ES population of the first pass, the second at 1.6 times it (default 10)",
    )
    servo.add_argument(
        "--bootstrap", type=int, default=3,
        help="bootstrap refits over resampled segments, for the spread (default 3)",
    )  # fmt: skip
    servo.add_argument(
        "--restarts", type=int, default=3,
        help="CMA-ES runs: from the nominal servo, then with its armature moved (default 3)",
    )  # fmt: skip
    servo.add_argument(
        "--threads", type=int,
        help="rollouts in parallel (default: every CPU this process may use; the fit is"
        " the same)",
    )  # fmt: skip
    add(servo, "--seed", "CMA-ES seed")
    servo.add_argument(
        "--no-polish", action="store_true",
        help="keep CMA-ES's best point: no least-squares polish, no hops (a quick, rough fit)",
    )  # fmt: skip


@dataclass(frozen=True)
class ServoFitRequest:
    """A servo fit ``fit`` is asked for (servo logs given); the search's settings are
    :func:`~dogzilla_gait.identify.servos.fit_servos`'s.

    Attributes:
        logs: folders of ``calibrate --stand`` or ``--floor`` sessions.
        out: the calibration file its servos section is merged into (its kinematics, if
            any, are the geometry the logs are replayed on).
        report: a new folder for measured vs simulated traces and fit.json (None: none).
        sharing: ``shared`` or ``per-kind`` parameters.
        generations: CMA-ES generations per restart.
        population: CMA-ES population of the first pass.
        bootstrap: bootstrap refits, for the spread.
        seed: the CMA-ES seed.
        restarts: CMA-ES runs per population.
        threads: rollouts in parallel (None: every CPU this process may use).
        polish: polish CMA-ES's best point by least squares (and hops).
    """

    logs: Tuple[str, ...]
    out: str
    report: Optional[str]
    sharing: str
    generations: int
    population: int
    bootstrap: int
    seed: int
    restarts: int
    threads: Optional[int]
    polish: bool


def _holds(folder: str, name: str) -> bool:
    from pathlib import Path

    p = Path(folder)
    return (p / name).exists() or (p / (name + ".part")).exists() or p.name == name


def run_fit(args: argparse.Namespace) -> int:
    """Fit, print the table, merge the section into ``--out``."""
    from dogzilla_gait.deploy.log_schemas import SERVO_LOG
    from dogzilla_gait.errors import ConfigError

    servo = [_holds(folder, SERVO_LOG.file_name) for folder in args.logs]
    if any(servo):
        if not all(servo):
            raise ConfigError(
                "the folders mix servo logs and other logs",
                "fit servo sessions (calibrate --stand/--floor) and kinematic ones separately",
            )
        return _fit_servos(
            ServoFitRequest(
                logs=tuple(args.logs),
                out=args.out,
                report=args.report,
                sharing=args.sharing,
                generations=args.generations,
                population=args.population,
                bootstrap=args.bootstrap,
                seed=args.seed,
                restarts=args.restarts,
                threads=args.threads,
                polish=not args.no_polish,
            )
        )
    from dogzilla_gait.identify.kinematics import (
        DEFAULT_MAX_RMS_STEPS,
        fit_kinematics,
        fit_table,
        load_kinematic_logs,
        with_report,
    )
    from dogzilla_gait.policies.calibration import merge_kinematics

    pairs = load_kinematic_logs(args.logs)
    limit = DEFAULT_MAX_RMS_STEPS if args.max_rms_steps is None else args.max_rms_steps
    fit = fit_kinematics(pairs, max_rms_steps=limit)
    kin = with_report(fit, pairs.sources, pairs.firmware)
    for line in fit_table(fit):
        print(line)
    merge_kinematics(args.out, kin)
    print(f"wrote the kinematics section of {args.out}; deploy with --calibration {args.out}")
    return 0


def show_progress(logger: logging.Logger) -> None:
    """Print ``logger``'s progress lines to stderr, each with the seconds since now."""
    import time

    start = time.monotonic()

    class Elapsed(logging.Formatter):
        def format(self, record: logging.LogRecord) -> str:
            return f"[{time.monotonic() - start:6.0f} s] {record.getMessage()}"

    if not any(getattr(h, "dogzilla_progress", False) for h in logger.handlers):
        handler = logging.StreamHandler()
        handler.setFormatter(Elapsed())
        handler.dogzilla_progress = True  # type: ignore[attr-defined]
        logger.addHandler(handler)
    logger.setLevel(logging.INFO)


def _fit_servos(request: ServoFitRequest) -> int:
    """Fit the servos to ``request.logs``, print the table, merge the section into
    ``request.out`` (and write the report)."""
    from pathlib import Path

    from dogzilla_gait.errors import ArtifactError
    from dogzilla_gait.identify import servo_logs, servo_replay, servos
    from dogzilla_gait.policies.calibration import load_calibration, merge_servos
    from dogzilla_gait.policies.calibration_data import DEFAULT_KINEMATICS

    r = request
    out = Path(r.out)
    kin = load_calibration(out).kinematics if out.exists() else DEFAULT_KINEMATICS
    if r.report and Path(r.report).exists():
        raise ArtifactError(f"{r.report} exists already", "choose another --report folder")
    logs = servo_logs.load_servo_logs(r.logs, kin)
    print(
        f"{len(logs.windows)} segments of {len(logs.sources)} --{logs.mode} session(s); "
        + servos.search_plan(r.population, r.restarts, r.generations, r.sharing),
        flush=True,
    )
    show_progress(servos.LOG)
    fit = servos.fit_servos(
        logs,
        kin,
        r.sharing,
        r.generations,
        r.population,
        r.bootstrap,
        r.seed,
        r.restarts,
        r.threads,
        polish_ends=r.polish,
    )
    for line in servos.fit_table(fit):
        print(line)
    if r.report:
        from dogzilla_gait.identify.servo_report import write_report

        written = write_report(r.report, fit, logs, servo_replay.Replay(logs.mode, kin, 2))
        print(f"report: {', '.join(str(p) for p in written)}")
    merge_servos(out, servos.with_report(fit, logs))
    print(f"wrote the servos section of {out}; train or emulate with --calibration {out}")
    return 0


def configure_bench_kinematics(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bench kinematics``."""
    add(
        parser,
        "--wire",
        "run calibrate's session through a pty emulator of each truth (real time)",
    )
    add(parser, "--sim", "with --wire: the emulator's body is MuJoCo, lifted")
    parser.add_argument(
        "--grid", type=int, nargs=3, default=[4, 3, 4], metavar=("NX", "NY", "NZ"),
        help="calibration grid (default 4 3 4, calibrate's default)",
    )  # fmt: skip


def run_bench_kinematics(args: argparse.Namespace) -> int:
    """Fit every bench truth and print truth, recovered value and error per parameter."""
    import numpy as np

    from dogzilla_gait.deploy.calibration.kinematic_session import plan_kinematics
    from dogzilla_gait.errors import ConfigError
    from dogzilla_gait.identify.kinematics import (
        BENCH_TRUTHS,
        fit_kinematics,
        simulate_pairs,
    )
    from dogzilla_gait.identify.recovery import kinematic_session_pairs

    if args.sim and not args.wire:
        raise ConfigError("--sim needs --wire", "add --wire, or drop --sim")
    plan = plan_kinematics(args.grid)
    how = "pty emulator" + (" (MuJoCo, lifted)" if args.sim else "") if args.wire else "no wire"
    print(f"{plan.n_poses} poses per session, pairs through the vendor byte maps; {how}")
    print("| truth | L1, L2, L3 (mm) | offsets (deg) | signs | fitted L1, L2, L3 | fitted offsets "
          "| signs | max error |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    worst = [0.0, 0.0]
    for name, truth in BENCH_TRUTHS:
        pairs = kinematic_session_pairs(truth, plan, args.sim) if args.wire else None
        if pairs is None:
            pairs = simulate_pairs(truth, plan.poses_mm)
        k = fit_kinematics(pairs).kinematics
        lengths = [(truth.l1_mm, k.l1_mm), (truth.l2_mm, k.l2_mm), (truth.l3_mm, k.l3_mm)]
        offsets = list(zip(truth.servo_offset_deg, k.servo_offset_deg))
        err_mm = max(abs(b - a) for a, b in lengths)
        err_deg = max(abs(b - a) for a, b in offsets)
        worst = [max(worst[0], err_mm), max(worst[1], err_deg)]

        def cells(pairs_: List[Tuple[float, float]], i: int) -> str:
            return ", ".join(f"{p[i]:.2f}" for p in pairs_)

        def signs(values: Any) -> str:
            return " ".join("+" if v > 0 else "-" for v in values)

        exact = "" if np.array_equal(k.servo_sign, truth.servo_sign) else " (WRONG)"
        print(
            f"| {name} | {cells(lengths, 0)} | {cells(offsets, 0)} | {signs(truth.servo_sign)} "
            f"| {cells(lengths, 1)} | {cells(offsets, 1)} | {signs(k.servo_sign)}{exact} "
            f"| {err_mm:.2f} mm, {err_deg:.2f} deg |"
        )
    print(f"worst error: {worst[0]:.2f} mm, {worst[1]:.2f} deg")
    return 0


def configure_bench_servos(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bench servos``."""
    add(
        parser,
        "--wire",
        "run calibrate --stand's full session through a pty emulator of each truth"
        " (MuJoCo, lifted, real time)",
    )
    parser.add_argument("--generations", type=int, default=50, help="CMA-ES generations")
    parser.add_argument(
        "--population",
        type=int,
        default=10,
        help="CMA-ES population of the first pass, the second at 1.6 times it",
    )
    parser.add_argument(
        "--restarts", type=int, default=3, help="CMA-ES runs per population (default 3)"
    )
    parser.add_argument(
        "--seeds", type=int, default=1,
        help="simulated sessions per truth, each with its own jitter (default 1; no --wire)",
    )  # fmt: skip
    parser.add_argument(
        "--short", action="store_true", help="the tests' short session instead of the default plan"
    )
    parser.add_argument(
        "--no-polish", action="store_true",
        help="keep CMA-ES's best point: no least-squares polish, no hops (a quick, rough fit)",
    )  # fmt: skip
    parser.add_argument(
        "--floor", action="store_true",
        help="calibrate --floor's session (robot on the floor) instead of --stand's",
    )  # fmt: skip
    parser.add_argument(
        "--json", metavar="F", help="write the rows, the pass rate and their provenance here"
    )


def _servo_line(row: Dict[str, Any]) -> str:
    kp, kv, arm, delay = row["kp"], row["kv"], row["armature"], row["delay_s"]
    before, after = row["rmse_before_rad"], row["rmse_after_rad"]
    return (
        f"| {row['truth']} | {row['seed']} | {kp[0]:.3f} / {kp[1]:.3f} / {100 * kp[2]:+.1f} % "
        f"| {kv[0]:.4f} / {kv[1]:.4f} / {100 * kv[2]:+.1f} % "
        f"| {100 * row['kv_plus_damping_err']:+.1f} % "
        f"| {1e3 * arm[0]:.2f} / {1e3 * arm[1]:.2f} / {100 * arm[2]:+.0f} % "
        f"| {1000 * delay[0]:.1f} / {1000 * delay[1]:.1f} / {1000 * delay[2]:.1f} ms "
        f"| {row['deadband_rad'][0]:.4f} / {row['deadband_rad'][1]:.4f} "
        f"| {before:.4f} -> {after:.4f} ({before / max(after, 1e-12):.1f}x) "
        f"| {'yes' if row['passed'] else 'NO'} |"
    )


def run_bench_servos(args: argparse.Namespace) -> int:
    """Fit every bench truth (and seed), print truth, recovered value, error and RMSE, and
    the pass rate against :func:`~dogzilla_gait.identify.recovery.servo_criterion`;
    ``--json`` keeps them with provenance."""
    import tempfile
    from pathlib import Path

    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.deploy.calibration.servo_session import plan_servos
    from dogzilla_gait.deploy.wire.firmware import stand_servo_deg
    from dogzilla_gait.errors import ArtifactError
    from dogzilla_gait.identify import servo_logs, servo_sim, servos
    from dogzilla_gait.identify.recovery import servo_criterion, servo_row, servo_session_log
    from dogzilla_gait.provenance import bench_record

    for flag in ("generations", "restarts", "seeds"):
        require_positive(f"--{flag}", getattr(args, flag))
    if args.json and Path(args.json).exists():
        raise ArtifactError(f"{args.json} exists already", "choose another --json file")
    mode = "floor" if args.floor else "stand"
    plan = plan_servos(mode, stand_servo_deg(), **(servo_sim.SHORT_PLAN if args.short else {}))
    how = f"pty emulator (MuJoCo, {'on the floor' if args.floor else 'lifted'}, real time)"
    how = how if args.wire else "simulated logs, no wire"
    seeds = [1] if args.wire else list(range(1, args.seeds + 1))
    print(
        f"--{mode} session of {plan.duration_s:.1f} s ({len(plan.segments)} segments), {how}; "
        + servos.search_plan(args.population, args.restarts, args.generations, "shared")
    )
    print("| truth | seed | kp truth / fit / err | kv truth / fit / err | kv + damping err"
          " | armature (g·m²) truth / fit / err | delay truth / fit / err"
          " | deadband truth / fit | RMSE nominal -> fit (rad) | passed |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for name, truth in servo_sim.BENCH_TRUTHS:
        for seed in seeds:
            with tempfile.TemporaryDirectory() as folder:
                if args.wire:
                    servo_session_log(truth, plan, Path(folder))
                else:
                    servo_sim.simulate_session(
                        truth, plan, Path(folder) / "servos.jsonl", seed=seed
                    )
                fit = servos.fit_servos(servo_logs.load_servo_logs([folder]),
                                        generations=args.generations,
                                        population=args.population, bootstrap=0,
                                        restarts=args.restarts,
                                        polish_ends=not args.no_polish)  # fmt: skip
            rows.append(servo_row(name, seed, truth, fit, mode))
            print(_servo_line(rows[-1]), flush=True)
    passed = sum(row["passed"] for row in rows)
    print(f"passed: {passed} of {len(rows)} ({servo_criterion(mode)})")
    if args.json:
        record = bench_record("servos", rows, passed, len(rows), servo_criterion(mode))
        record["settings"] = {"wire": bool(args.wire), "short": bool(args.short), "mode": mode,
                              "generations": args.generations, "population": args.population,
                              "restarts": args.restarts, "polish": not args.no_polish,
                              "plan_s": plan.duration_s}  # fmt: skip
        write_json_atomic(args.json, record)
        print(f"wrote {args.json}")
    return 0
