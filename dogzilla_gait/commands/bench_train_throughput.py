"""``dogzilla-gait bench train-throughput``: physics steps/s inside PPO against a bare
``mj_step`` loop on the same two cores (the measurement:
:mod:`dogzilla_gait.train.throughput`)."""

from __future__ import annotations

import argparse
from typing import Any, Dict

from dogzilla_gait.arguments import require_positive
from dogzilla_gait.errors import ParameterError
from dogzilla_gait.train import throughput  # numpy only: the bench's defaults


def configure_bench_train_throughput(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bench train-throughput``."""
    parser.add_argument(
        "--config",
        default=throughput.DEFAULT_CONFIG,
        help=f"the per-cycle env's training config (default {throughput.DEFAULT_CONFIG})",
    )
    parser.add_argument(
        "--command-config",
        default=throughput.DEFAULT_COMMAND_CONFIG,
        help=f"the command env's training config (default {throughput.DEFAULT_COMMAND_CONFIG})",
    )
    parser.add_argument(
        "--timesteps", type=int, default=4096, help="PPO env steps to time (default 4096)"
    )
    parser.add_argument(
        "--bare-s", type=float, default=10.0, help="seconds each bare measurement runs"
    )
    parser.add_argument(
        "--short",
        action="store_true",
        help="a pipeline check: 256 env steps, 1 s bare sides, rollouts of 128 steps per env",
    )
    parser.add_argument("--json", help="write the numbers (ratios, rates, provenance) here")


def _print_result(r: Dict[str, Any]) -> None:
    """One env's lines: the bare and PPO rates, their ratio and the load around them."""
    env = f"{r['env_id']} ({r['config']})"
    print(f"{env}: {r['n_envs']} envs ({r['vec_env']}), {r['ppo_env_steps']:.0f} env steps")
    drift = f"before {r['bare_before_steps_per_s']:.0f}, after {r['bare_after_steps_per_s']:.0f}"
    worlds = f"{r['bare_worlds']} worlds, {r['bare_rough_worlds']} rough"
    bare = r["bare_steps_per_s"]
    print(f"  bare mj_step, {throughput.BARE_WORKERS} workers  {bare:10.0f} steps/s  ({drift})")
    print(f"    replaying {worlds}")
    print(f"  inside PPO                {r['ppo_steps_per_s']:10.0f} physics steps/s")
    print(f"  ratio                     {r['ratio']:10.3f}")
    load = ", ".join(f"{v:.2f}" for v in r["load_average_1min"])
    print(f"  load average (1 min) before, after: {load}")
    if r["cpu_ratio"] is not None:
        use = f"PPO used {r['ppo_core_share']:.2f} of the 2 cores"
        print(f"  per CPU second            {r['cpu_ratio']:10.3f}  ({use})")


def run_bench_train_throughput(args: argparse.Namespace) -> int:
    """Measure and print each env's ratio; write ``--json`` with the provenance."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.provenance import bench_record

    timesteps, bare_s, overrides = args.timesteps, args.bare_s, []
    if args.short:
        timesteps, bare_s, overrides = 256, 1.0, ["ppo.n_steps=128"]
    require_positive("--timesteps", timesteps)
    if not bare_s > 0:
        raise ParameterError(f"--bare-s {bare_s} is not a duration", "give seconds > 0, e.g. 10")
    result = throughput.measure_all(
        [args.config, args.command_config], timesteps, bare_s, overrides
    )
    for r in result["envs"].values():
        _print_result(r)
    if args.json:
        ratios = [r["ratio"] for r in result["envs"].values()]
        goal = throughput.GOAL_RATIO
        passed = sum(int(ratio >= goal) for ratio in ratios)
        criterion = f"ratio of physics steps/s inside PPO to the bare loop >= {goal}, per env"
        record = bench_record("train-throughput", result, passed, len(ratios), criterion)
        write_json_atomic(args.json, record, overwrite=True)
        print(f"wrote {args.json}")
    return 0
