"""``dogzilla-gait bench policy RUN_DIR|POLICY.npz``: the numpy actor's time per tick
against torch's ``model.predict`` on the same observations (the measurement:
:mod:`dogzilla_gait.train.policy_bench`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Dict

from dogzilla_gait.arguments import add
from dogzilla_gait.errors import ConfigError


def configure_bench_policy(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench policy``."""
    parser.add_argument("target", help="a training run directory, or a policy file (.npz)")
    parser.add_argument("--calls", type=int, default=10_000, help="calls per side (default 10000)")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds (default 5)")
    add(parser, "--model", "which saved policy of a run directory (a policy file names its own)")
    add(parser, "--seed", "seed of the observations")
    add(parser, "--json", "also write the numbers to this JSON file")


def run_bench_policy(args: argparse.Namespace) -> int:
    """Time the numpy actor and the torch policy per call; print, and write ``--json``."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.train.policy_bench import bench_policy

    if args.calls < 100 or args.rounds < 1:
        raise ConfigError(
            f"--calls {args.calls} / --rounds {args.rounds} is too few for a p99",
            "use --calls 1000 or more and --rounds 1 or more",
        )
    target = Path(args.target)
    actor, result = bench_policy(target, args.calls, args.rounds, args.model, args.seed)
    _print_bench(args.calls, actor, result)
    if args.json:
        write_json_atomic(args.json, result, overwrite=True)
    return 0


def _print_bench(calls: int, actor: Any, result: Dict[str, Any]) -> None:
    """The bench's lines, for ``calls`` observations per side."""
    from dogzilla_gait.train.policy_bench import TICK_BUDGET_S

    sizes = [w.shape[0] for w, _ in actor.hidden]
    print(
        f"policy {actor.metadata['network']['activation']} {sizes}, "
        f"{len(actor.obs_fields)} observations -> {len(actor.action_fields)} actions; "
        f"{calls} single-observation calls per side"
    )
    print(
        f"numpy actor.act      median {result['numpy_median_s'] * 1e6:8.1f} us   "
        f"p99 {result['numpy_p99_s'] * 1e6:8.1f} us"
    )
    print(
        f"torch model.predict  median {result['torch_median_s'] * 1e6:8.1f} us   "
        f"p99 {result['torch_p99_s'] * 1e6:8.1f} us   (with VecNormalize scaling, 1 thread)"
    )
    if "decision_median_s" in result:
        fits = "within" if result["decision_median_s"] < TICK_BUDGET_S else "OVER"
        print(
            f"one decision (obs + actor + half_cycle_gait) median "
            f"{result['decision_median_s'] * 1e6:8.1f} us   "
            f"p99 {result['decision_p99_s'] * 1e6:8.1f} us   ({fits} "
            f"{TICK_BUDGET_S * 1e3:.0f} ms; {calls} recorded observations of its env)"
        )
    verdict = "within" if result["numpy_p99_s"] < TICK_BUDGET_S else "OVER"
    print(
        f"ratio torch/numpy {result['ratio_torch_over_numpy']:.1f}x; numpy p99 {verdict} the "
        f"{TICK_BUDGET_S * 1e3:.0f} ms tick budget; "
        f"max |action difference| {result['max_abs_action_diff']:.2e}; "
        f"load average {result['load_average_1min']:.2f} on {result['cpu_count']} CPUs"
    )
