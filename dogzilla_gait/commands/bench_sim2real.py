"""``dogzilla-gait bench sim2real``: calibrate, fit, search and walk drawn bench robots
through the wire (the pipeline of :mod:`dogzilla_gait.bench_robot.sim2real`), print the
table and the pass rate.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from dogzilla_gait.bench_robot.sim2real import (
    JUDGE_SEED,
    Plan,
    ablation_lines,
    bench_robot,
    passes,
    table_lines,
)
from dogzilla_gait.errors import ArtifactError, ParameterError


def configure_bench_sim2real(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bench sim2real``."""
    parser.add_argument("--robots", type=int, default=8, help="bench robots to draw (default 8)")
    parser.add_argument(
        "--seed",
        type=int,
        default=JUDGE_SEED,
        help=f"first robot's seed (default {JUDGE_SEED}; seeds 0-999 are for development)",
    )
    parser.add_argument(
        "--short", action="store_true", help="one short pass per robot: checks the pipeline"
    )
    parser.add_argument(
        "--ablate",
        action="store_true",
        help="also walk each row once with each group of the robot's physics at the"
        " defaults (what sets the walk)",
    )
    parser.add_argument("--json", help="write every robot's numbers and the provenance here")
    parser.add_argument("--work", help="keep the sessions, fits and logs in this new folder")


def run_bench_sim2real(args: argparse.Namespace) -> int:
    """Bench ``--robots`` drawn robots from ``--seed``; print the table, write ``--json``."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.provenance import bench_record

    if args.robots < 1:
        raise ParameterError(
            f"--robots {args.robots} must be at least 1", "give --robots 1 or more"
        )
    if args.seed < 0:
        raise ParameterError(f"--seed {args.seed} is negative", "give a seed >= 0")
    if args.work and Path(args.work).exists():
        raise ArtifactError(f"{args.work} exists already", "choose a new --work folder")
    plan = Plan.short() if args.short else Plan.full()
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(args.work) if args.work else Path(scratch)
        robots = []
        for seed in range(args.seed, args.seed + args.robots):
            print(f"robot random:{seed} ...", flush=True)
            robots.append(bench_robot(seed, plan, root / f"robot-{seed}", args.ablate))
            print("\n".join(table_lines(robots[-1:])[2:]), flush=True)
    passed = sum(passes(r) for r in robots)
    print("\n".join(table_lines(robots)))
    if args.ablate:
        print("\n".join(ablation_lines(robots)))
    print(f"{passed} of {len(robots)} robots meet the goal")
    if args.json:
        criterion = (
            "held-out servo RMSE cut 3x (or to 1.5 read-back steps), gait-stream error <= 20 "
            "mrad, walked speed within 10 % of the fitted prediction at every speed"
        )
        doc = bench_record(
            "sim2real", {"short": args.short, "ablate": args.ablate}, passed, len(robots), criterion
        )
        doc["robots"] = robots
        write_json_atomic(args.json, doc, overwrite=True)
        print(f"wrote {args.json}")
    return 0
