"""``bench top-speed``: the highest target speed a gait table really tracks.

A row of the table counts only if, in randomised worlds (foot friction, masses, servo
gains, 40-100 ms latency; one world per episode), its measured speed is within
:data:`TRACKING_TOLERANCE` of the target, the body tilts at most :data:`MAX_TILT_DEG`, the
feet slide at most the realism gate's slip limit per stance, nothing falls, and the
convergence check (:mod:`dogzilla_gait.evaluation.convergence`, in the nominal world) calls its
speed trustworthy. The bench reports the highest such target.
"""

from __future__ import annotations

import argparse
from typing import Any, Dict, List, Mapping, Optional, Sequence

from dogzilla_gait.arguments import (
    add,
    add_json_output,
    check_episode_args,
    check_json_output,
)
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


def configure_bench_top_speed(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench top-speed``."""
    parser.add_argument("gait", help="a gait table (JSON), e.g. runs/fast/best_gait.json")
    add(parser, "--episodes", "randomised worlds per speed", default=3)
    add(parser, "--cycles", "gait cycles per episode", default=10)
    add(parser, "--seed", "first episode seed", default=HELD_OUT_SEED)
    add_json_output(parser, "every row and the top speed")


def run_bench_top_speed(args: argparse.Namespace) -> int:
    """Evaluate every row of a gait table under the gates; print the top speed."""

    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.envs import realism
    from dogzilla_gait.envs.evaluate import evaluate_params
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
    from dogzilla_gait.evaluation import convergence
    from dogzilla_gait.evaluation.report import RANDOMIZE_OPTIONS
    from dogzilla_gait.policies.gait_file import load_gait_file

    check_episode_args(args, example_cycles=10)
    check_json_output(args)
    gait = load_gait_file(args.gait)
    speeds = gait.speeds or [0.10]
    limits = realism.RealismLimits()
    rows: List[Dict[str, Any]] = []
    for speed in speeds:
        params = gait.params_for_speed(speed)
        env = DogzillaGaitEnv(
            control_period_s=gait.sample_period_s,
            max_cycles=args.cycles,
            randomize=True,
            randomize_options=RANDOMIZE_OPTIONS,
        )
        try:
            metrics = evaluate_params(
                env, params, speed, episodes=args.episodes, seed=args.seed, cycles=args.cycles
            )
        finally:
            env.close()
        verdict = convergence.check_convergence(
            params, speed, {"control_period_s": gait.sample_period_s}, seed=args.seed
        )
        passed = gates(speed, metrics, verdict["trustworthy"], limits.slip_mm)
        rows.append(
            {
                "target_speed_mps": speed,
                "gates": passed,
                "metrics": metrics,
                "convergence": verdict,
            }
        )
        failed = [name for name in GATE_NAMES if not passed[name]]
        worst = max(verdict["variants"], key=lambda r: r["change"])
        print(
            f"{speed:.3f} m/s: {metrics['mean_speed_mps']:.3f} m/s randomised "
            f"(kinematic {metrics['kinematic_speed_mps']:.3f}), tilt "
            f"{metrics['max_tilt_deg']:.1f} deg, slip {metrics[metric_names.CONTACT_SLIP]:.1f} mm, "
            f"falls {metrics['falls']}, worst convergence change {worst['change'] * 100:.1f} % "
            f"({worst['name']}): " + ("passes" if not failed else "fails " + ", ".join(failed))
        )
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
