"""``dogzilla-gait bench env``: each env's physics steps per second against raw ``mj_step``
(:func:`dogzilla_gait.envs.step_timing.time_env`).

MuJoCo is imported inside :func:`run_bench_env`, so ``--help`` never loads it.
"""

from __future__ import annotations

import argparse
from typing import Any, Callable, Dict, List


def configure_bench_env(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench env``."""
    parser.add_argument("--cycles", type=int, default=20, help="DogzillaGait-v1 cycles to time")
    parser.add_argument(
        "--ticks", type=int, default=1000, help="DogzillaResidual-v0 control ticks to time"
    )
    parser.add_argument("--repeats", type=int, default=3, help="alternating timing rounds")
    parser.add_argument(
        "--env",
        choices=("gait", "residual", "all"),
        default="all",
        help="which env to time (default both)",
    )
    parser.add_argument("--json", help="write raw_steps_per_s, env_steps_per_s, ratio here")


def run_bench_env(args: argparse.Namespace) -> int:
    """Raw ``mj_step`` throughput against each env's physics steps per second, one process."""
    import numpy as np

    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.envs import ENV_ID, RESIDUAL_ENV_ID
    from dogzilla_gait.envs.step_timing import time_env

    def gait() -> Any:
        from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

        return DogzillaGaitEnv(max_cycles=10**9)

    def residual() -> Any:
        from dogzilla_gait.envs.residual_env import DogzillaResidualEnv

        return DogzillaResidualEnv(max_duration_s=1e9)

    plan: List[tuple] = []
    if args.env in ("gait", "all"):
        plan.append((ENV_ID, gait, args.cycles))
    if args.env in ("residual", "all"):
        plan.append((RESIDUAL_ENV_ID, residual, args.ticks))
    results: Dict[str, Any] = {}
    for env_id, make, steps in plan:
        build: Callable[[], Any] = make
        env = build()
        try:
            action = np.zeros(env.action_space.shape, dtype=np.float32)
            result = time_env(env, steps, action, args.repeats)
        finally:
            env.close()
        results[env_id] = result
        print(f"{env_id}")
        print(f"  raw mj_step loop  {result['raw_steps_per_s']:12.0f} steps/s")
        print(f"  env step()        {result['env_steps_per_s']:12.0f} physics steps/s")
        spread = f"rounds {min(result['ratios']):.3f}-{max(result['ratios']):.3f}"
        print(f"  ratio env/raw     {result['ratio']:12.3f}   (same physics; {spread})")
        print(f"  ratio in CPU time {result['cpu_ratio']:12.3f}   (this process only)")
    if args.json:
        # One env: its numbers at the top level; both: one entry per env id.
        doc = next(iter(results.values())) if len(results) == 1 else results
        write_json_atomic(args.json, doc, overwrite=True)
    return 0
