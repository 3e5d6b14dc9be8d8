"""``dogzilla-gait bench ik``: the closed-form vectorised IK against the thesis' least squares.

SciPy (the least-squares solve) is imported inside :func:`run_bench_ik`, so ``--help``
never loads it; the CLI refuses the command up front when it is not installed.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import timeit
from typing import Any, Callable

import numpy as np

from dogzilla_gait.arguments import add, check_json_output, require_positive
from dogzilla_gait.atomic import write_json_atomic
from dogzilla_gait.policies.kinematics import (
    LEG_NAMES,
    LEGS,
    foot_positions,
    joint_angles,
    joint_angles_all,
    leg_frame_to_body,
    sample_leg_limit_box,
)

# The requirement on the closed-form IK: at least this many times the solutions per second
# of the thesis' least-squares IK (one solve per target), on the same targets.
REQUIRED_IK_RATIO = 1000.0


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


def _seconds_per_call(fn: Callable[[], Any], repeats: int = 3) -> float:
    """Best time of one call of a fast function (timeit's autorange, best of repeats)."""
    timer = timeit.Timer(fn)
    loops, _ = timer.autorange()
    return min(timer.repeat(repeat=repeats, number=loops)) / loops


def run_bench_ik(args: argparse.Namespace) -> int:
    """Closed-form vectorised IK against the thesis' per-target least-squares solve."""
    require_positive("--targets", args.targets)
    from dogzilla_gait.evaluation import ik_numeric

    check_json_output(args)
    per_leg = math.ceil(args.targets / len(LEGS))
    n = per_leg * len(LEGS)
    rng = np.random.default_rng(args.seed)
    box = sample_leg_limit_box(n, rng).reshape(per_leg, len(LEGS), 3)
    targets = leg_frame_to_body(box)  # (per_leg, 4, 3), body frame, m

    q_vec = joint_angles_all(targets)
    t_all = _seconds_per_call(lambda: joint_angles_all(targets))
    t_legs = _seconds_per_call(
        lambda: [joint_angles(targets[:, i], name) for i, name in enumerate(LEG_NAMES)]
    )

    q_ls = np.empty_like(q_vec)
    residual = np.empty(q_vec.shape[:-1])
    ik_numeric.solve_least_squares(targets[0, 0], LEG_NAMES[0])  # import SciPy untimed
    start = time.perf_counter()
    for i, name in enumerate(LEG_NAMES):
        for k in range(per_leg):
            q_ls[k, i], residual[k, i] = ik_numeric.solve_least_squares(targets[k, i], name)
    t_ls = time.perf_counter() - start

    rate_all = n / t_all
    rate_legs = n / t_legs
    rate_ls = n / t_ls
    ratio = rate_all / rate_ls
    worst_rad = float(np.abs(q_vec - q_ls).max())
    worst_m = float(np.linalg.norm(foot_positions(q_vec) - foot_positions(q_ls), axis=-1).max())
    vec_error_m = float(np.linalg.norm(foot_positions(q_vec) - targets, axis=-1).max())
    unconverged = int(np.sum(residual > 1e-9))
    result = {
        "schema_version": 1,
        "kind": "dogzilla-gait/bench-ik",
        "targets": n,
        "seed": args.seed,
        "vectorised_all_legs_solutions_per_s": rate_all,
        "vectorised_per_leg_solutions_per_s": rate_legs,
        "least_squares_solutions_per_s": rate_ls,
        "ratio": ratio,
        "required_ratio": REQUIRED_IK_RATIO,
        "meets_requirement": bool(ratio >= REQUIRED_IK_RATIO),
        "worst_disagreement_rad": worst_rad,
        "worst_disagreement_m": worst_m,
        "vectorised_max_foot_error_m": vec_error_m,
        "least_squares_max_residual_m": float(residual.max()),
        "least_squares_unconverged": unconverged,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
    }
    verdict = "met" if result["meets_requirement"] else "NOT met"
    print(f"bench ik: {n} foot targets inside LEG_LIMIT, {per_leg} per leg, seed {args.seed}")
    print(f"  vectorised, joint_angles_all (4 legs at once): {rate_all:12.4g} solutions/s")
    print(f"  vectorised, joint_angles (one call per leg):   {rate_legs:12.4g} solutions/s")
    print(f"  least squares on eq. 12, one solve per target: {rate_ls:12.4g} solutions/s")
    print(
        f"  ratio vectorised / least squares: {ratio:.0f}x "
        f"(required: at least {REQUIRED_IK_RATIO:g}x the least-squares rate: {verdict})"
    )
    print(
        f"  worst disagreement: {worst_rad:.2e} rad in a joint angle, {worst_m:.2e} m at the "
        f"foot; least-squares residual <= {residual.max():.1e} m, {unconverged} unconverged"
    )
    if args.json:
        write_json_atomic(args.json, result, overwrite=True)
        print(f"  wrote {args.json}")
    if ratio < args.min_ratio:
        print(f"bench ik: ratio {ratio:.0f}x is below --min-ratio {args.min_ratio:g}")
        return 1
    return 0
