"""``bench top-speed``: the highest target speed a gait table really tracks.

A row of the table counts only if, in randomised worlds (foot friction, masses, servo
gains, 40-100 ms latency; one world per episode), its measured speed is within
:data:`TRACKING_TOLERANCE` of the target, the body tilts at most :data:`MAX_TILT_DEG`, the
feet slide at most the realism gate's slip limit per stance, nothing falls, and the
convergence check (:mod:`dogzilla_gait.evaluation.convergence`, in the nominal world) calls its
speed trustworthy. The bench (``dogzilla-gait bench top-speed``) reports the highest such
target.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Sequence

from dogzilla_gait.envs import metrics as metric_names

TRACKING_TOLERANCE = 0.10
MAX_TILT_DEG = 10.0
HELD_OUT_SEED = 200_000  # apart from search trial seeds (0..) and the configs' eval seeds
GATE_NAMES = ("tracked", "tilt", "slip", "no_falls", "converged")


def gates(
    target_speed_mps: float,
    metrics: Mapping[str, Any],
    trustworthy: bool,
    slip_limit_mm: float,
) -> Dict[str, bool]:
    """Which of the bench's gates one row passes (randomised-world metrics, verdict)."""
    speed = float(metrics["mean_speed_mps"])
    return {
        "tracked": abs(speed - target_speed_mps) <= TRACKING_TOLERANCE * target_speed_mps,
        "tilt": float(metrics["max_tilt_deg"]) <= MAX_TILT_DEG,
        "slip": float(metrics[metric_names.CONTACT_SLIP] or 0.0) <= slip_limit_mm,
        "no_falls": int(metrics["falls"]) == 0,
        "converged": bool(trustworthy),
    }


def top_speed(rows: Sequence[Mapping[str, Any]]) -> Optional[float]:
    """The highest ``target_speed_mps`` among rows whose gates all pass, or None."""
    passed = [float(r["target_speed_mps"]) for r in rows if all(r["gates"].values())]
    return max(passed) if passed else None


def judge_row(gait: Any, speed_mps: float, episodes: int, cycles: int, seed: int) -> Dict[str, Any]:
    """One row of the gait table (``gait``, a loaded gait file) at ``speed_mps``: its metrics in
    ``episodes`` randomised worlds of ``cycles`` cycles from ``seed``, its convergence verdict
    in the nominal world, and which gates it passes."""
    from dogzilla_gait.envs import realism
    from dogzilla_gait.envs.evaluate import evaluate_params
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
    from dogzilla_gait.evaluation import convergence
    from dogzilla_gait.evaluation.report import RANDOMIZE_OPTIONS

    params = gait.params_for_speed(speed_mps)
    env = DogzillaGaitEnv(
        control_period_s=gait.sample_period_s,
        max_cycles=cycles,
        randomize=True,
        randomize_options=RANDOMIZE_OPTIONS,
    )
    try:
        metrics = evaluate_params(
            env, params, speed_mps, episodes=episodes, seed=seed, cycles=cycles
        )
    finally:
        env.close()
    verdict = convergence.check_convergence(
        params, speed_mps, {"control_period_s": gait.sample_period_s}, seed=seed
    )
    passed = gates(speed_mps, metrics, verdict["trustworthy"], realism.RealismLimits().slip_mm)
    return {
        "target_speed_mps": speed_mps,
        "gates": passed,
        "metrics": metrics,
        "convergence": verdict,
    }
