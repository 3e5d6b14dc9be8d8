"""``dogzilla-gait bench ik``: the closed-form vectorised IK against the thesis' least squares
(:mod:`dogzilla_gait.evaluation.ik_bench`).

SciPy (the least-squares solve) is imported inside :func:`run_bench_ik`, so ``--help``
never loads it; the CLI refuses the command up front when it is not installed.
"""

from __future__ import annotations

import argparse

from dogzilla_gait.arguments import add, check_json_output, require_positive
from dogzilla_gait.atomic import write_json_atomic
from dogzilla_gait.evaluation.ik_bench import REQUIRED_IK_RATIO, measure_ik
from dogzilla_gait.policies.kinematics import LEGS


def configure_bench_ik(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench ik``."""
    parser.add_argument(
        "--targets",
        type=int,
        default=1000,
        help="foot targets inside LEG_LIMIT, spread over the four legs (rounded up to a "
        "multiple of 4)",
    )
    add(parser, "--seed", "seed of the targets")
    add(parser, "--json", "also write the numbers to this JSON file")
    add(parser, "--force", "overwrite an existing --json file")
    parser.add_argument(
        "--min-ratio",
        type=float,
        default=0.0,
        help="exit 1 if the speed ratio is below this (the requirement is "
        f"{REQUIRED_IK_RATIO:g}); 0 only reports",
    )


def run_bench_ik(args: argparse.Namespace) -> int:
    """Closed-form vectorised IK against the thesis' per-target least-squares solve."""
    require_positive("--targets", args.targets)
    check_json_output(args)
    r = measure_ik(args.targets, args.seed)
    n, ratio = r["targets"], r["ratio"]
    verdict = "met" if r["meets_requirement"] else "NOT met"
    print(
        f"bench ik: {n} foot targets inside LEG_LIMIT, {n // len(LEGS)} per leg, seed {args.seed}"
    )
    print(
        "  vectorised, joint_angles_all (4 legs at once): "
        f"{r['vectorised_all_legs_solutions_per_s']:12.4g} solutions/s"
    )
    print(
        "  vectorised, joint_angles (one call per leg):   "
        f"{r['vectorised_per_leg_solutions_per_s']:12.4g} solutions/s"
    )
    print(
        "  least squares on eq. 12, one solve per target: "
        f"{r['least_squares_solutions_per_s']:12.4g} solutions/s"
    )
    print(
        f"  ratio vectorised / least squares: {ratio:.0f}x "
        f"(required: at least {REQUIRED_IK_RATIO:g}x the least-squares rate: {verdict})"
    )
    print(
        f"  worst disagreement: {r['worst_disagreement_rad']:.2e} rad in a joint angle, "
        f"{r['worst_disagreement_m']:.2e} m at the foot; least-squares residual <= "
        f"{r['least_squares_max_residual_m']:.1e} m, {r['least_squares_unconverged']} unconverged"
    )
    if args.json:
        write_json_atomic(args.json, r, overwrite=True)
        print(f"  wrote {args.json}")
    if ratio < args.min_ratio:
        print(f"bench ik: ratio {ratio:.0f}x is below --min-ratio {args.min_ratio:g}")
        return 1
    return 0
