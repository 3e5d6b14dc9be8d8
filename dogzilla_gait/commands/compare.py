"""``dogzilla-gait compare RUN.jsonl``: a logged replay on the robot against the model.

Reads the log (:func:`~dogzilla_gait.identify.compare.read_run_log`), replays it in the
model of ``--calibration`` (default: the nominal model), prints a short table
(:mod:`dogzilla_gait.identify.compare_report`) and, with ``--out``, writes ``compare.json``
and ``compare.png`` (roll, pitch and the front-left leg's joints, robot against model).
Every input is checked before ``--out`` is made, and both files are written atomically.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from dogzilla_gait.errors import ArtifactError, ParameterError

OUT_FILES = ("compare.json", "compare.png")


def configure_compare(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``compare``."""
    parser.add_argument("log", metavar="RUN.jsonl", help="the log deploy --log wrote")
    parser.add_argument(
        "--distance-m",
        type=float,
        help="how far the robot walked, measured with a tape (m): gives its real speed",
    )
    parser.add_argument(
        "--calibration",
        metavar="F.json",
        help="replay in the model of this robot (dogzilla-gait fit); default the nominal one",
    )
    parser.add_argument("--out", metavar="DIR", help="write compare.json and compare.png here")


def run_compare(args: argparse.Namespace) -> int:
    """Check the inputs, replay the log in the model, print the table, write --out."""
    from dogzilla_gait.identify.compare import compare_run, read_run_log, simulate_run
    from dogzilla_gait.identify.compare_report import plot_compare, speed_line, summary_table
    from dogzilla_gait.policies.calibration import load_calibration

    if args.distance_m is not None and not (
        math.isfinite(args.distance_m) and args.distance_m >= 0
    ):
        raise ParameterError(
            f"--distance-m {args.distance_m} is not a distance",
            "give the distance the robot walked in metres, e.g. --distance-m 0.42",
        )
    calibration = load_calibration(args.calibration) if args.calibration else None
    run = read_run_log(Path(args.log))
    out = Path(args.out) if args.out else None
    if out is not None:
        taken = [name for name in OUT_FILES if (out / name).exists()]
        if taken:
            raise ArtifactError(f"{out / taken[0]} exists already", "choose another --out folder")
    sim = simulate_run(run, calibration)
    result = compare_run(run, sim, args.distance_m)
    result["calibration"] = args.calibration
    print(speed_line(result["speed"], args.calibration))
    print(f"{run.path}: {result['ticks']} ticks, {run.how_it_ended}; model: "
          f"{args.calibration or 'nominal'}")  # fmt: skip
    print(summary_table(result))
    if out is not None:
        from dogzilla_gait.atomic import undone_on_error, write_json_atomic

        with undone_on_error(out):
            out.mkdir(parents=True, exist_ok=True)
            plot_compare(out / "compare.png", run, sim)
            write_json_atomic(out / "compare.json", result)
        print(f"wrote {out / 'compare.json'} and {out / 'compare.png'}")
    return 0
