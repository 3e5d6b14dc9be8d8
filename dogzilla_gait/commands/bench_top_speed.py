"""``dogzilla-gait bench top-speed``: the highest target speed a gait table really tracks
(every row under the gates of :mod:`dogzilla_gait.evaluation.top_speed`).

MuJoCo is imported inside :func:`run_bench_top_speed`, so ``--help`` never loads it.
"""

from __future__ import annotations

import argparse
from typing import Any, Dict, List

from dogzilla_gait.arguments import (
    add,
    add_json_output,
    check_episode_args,
    check_json_output,
)
from dogzilla_gait.envs import metrics as metric_names
from dogzilla_gait.evaluation.top_speed import GATE_NAMES, HELD_OUT_SEED, judge_row, top_speed


def configure_bench_top_speed(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench top-speed``."""
    parser.add_argument("gait", help="a gait table (JSON), e.g. runs/fast/best_gait.json")
    add(parser, "--episodes", "randomised worlds per speed", default=3)
    add(parser, "--cycles", "gait cycles per episode", default=10)
    add(parser, "--seed", "first episode seed", default=HELD_OUT_SEED)
    add_json_output(parser, "every row and the top speed")


def _row_line(row: Dict[str, Any]) -> str:
    """One row's speeds, tilt, slip, falls, worst convergence change and gates, as a line."""
    metrics, passed = row["metrics"], row["gates"]
    failed = [name for name in GATE_NAMES if not passed[name]]
    worst = max(row["convergence"]["variants"], key=lambda r: r["change"])
    return (
        f"{row['target_speed_mps']:.3f} m/s: {metrics['mean_speed_mps']:.3f} m/s randomised "
        f"(kinematic {metrics['kinematic_speed_mps']:.3f}), tilt "
        f"{metrics['max_tilt_deg']:.1f} deg, slip {metrics[metric_names.CONTACT_SLIP]:.1f} mm, "
        f"falls {metrics['falls']}, worst convergence change {worst['change'] * 100:.1f} % "
        f"({worst['name']}): " + ("passes" if not failed else "fails " + ", ".join(failed))
    )


def run_bench_top_speed(args: argparse.Namespace) -> int:
    """Evaluate every row of a gait table under the gates; print the top speed."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.policies.gait_file import load_gait_file

    check_episode_args(args, example_cycles=10)
    check_json_output(args)
    gait = load_gait_file(args.gait)
    rows: List[Dict[str, Any]] = []
    for speed in gait.speeds or [0.10]:
        rows.append(judge_row(gait, speed, args.episodes, args.cycles, args.seed))
        print(_row_line(rows[-1]))
    best = top_speed(rows)
    if best is None:
        print("top speed: no row passes every gate")
    else:
        print(f"top speed: {best:.3f} m/s (tracked within 10 % in randomised worlds, all gates)")
    if args.json:
        doc = {"gait_file": str(args.gait), "top_speed_mps": best, "rows": rows}
        write_json_atomic(args.json, doc, overwrite=args.force)
        print(f"wrote {args.json}")
    return 0
