"""The closed-form vectorised IK against the thesis' least squares, timed on the same
foot targets (``dogzilla-gait bench ik``).

SciPy (the least-squares solve) is imported inside :func:`measure_ik`, so importing this
module never loads it.
"""

from __future__ import annotations

import math
import sys
import time
import timeit
from typing import Any, Callable, Dict

import numpy as np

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


def _seconds_per_call(fn: Callable[[], Any], repeats: int = 3) -> float:
    """Best time of one call of a fast function (timeit's autorange, best of repeats)."""
    timer = timeit.Timer(fn)
    loops, _ = timer.autorange()
    return min(timer.repeat(repeat=repeats, number=loops)) / loops


def measure_ik(targets_wanted: int, seed: int) -> Dict[str, Any]:
    """Time both IKs on ``targets_wanted`` foot targets inside LEG_LIMIT (rounded up to a
    multiple of 4, spread over the legs) drawn with ``seed``; their rates (solutions/s),
    ratio and disagreement (rad, m), as the bench's JSON record."""
    from dogzilla_gait.evaluation import ik_numeric

    per_leg = math.ceil(targets_wanted / len(LEGS))
    n = per_leg * len(LEGS)
    rng = np.random.default_rng(seed)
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
        "seed": seed,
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
    return result
