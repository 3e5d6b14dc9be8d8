"""``dogzilla-gait bench optimizers``: PPO, CMA-ES, random search and the baseline at one
simulated-time budget (the bench itself: :mod:`dogzilla_gait.train.bench`)."""

from __future__ import annotations

import argparse

from dogzilla_gait.arguments import add
from dogzilla_gait.commands.shared import command_line


def configure_bench_optimizers(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench optimizers``."""
    parser.add_argument(
        "--budget",
        type=float,
        default=6000.0,
        metavar="SIM_SECONDS",
        help="simulated seconds each method may consume (default 6000)",
    )
    add(parser, "--json", "write the table (and every metric) to this JSON file")
    parser.add_argument("--out", help="directory for the methods' runs (default runs/bench-<time>)")
    for method, label in (("ppo", "PPO"), ("search", "search")):  # the configs they start from
        parser.add_argument(
            f"--{method}-config",
            default=f"configs/{method}.yaml",
            help=f"{label} config (default %(default)s)",
        )
    add(parser, "--baseline")
    parser.add_argument(
        "--methods", default="baseline,ppo,cmaes,random", help="comma-separated subset"
    )
    add(parser, "--episodes", "held-out episodes per speed", default=2)
    add(
        parser,
        "--randomize",
        "train, search and evaluate every method in randomised worlds (friction, "
        "masses, servo gains, latency drawn per episode; search trials on varying seeds)",
    )
    add(parser, "--seed", "seed of every method")
    add(parser, "--no-progress", "no progress bars")


def run_bench_optimizers(args: argparse.Namespace) -> int:
    """PPO, CMA-ES, random search and the baseline at one simulated-time budget."""
    from dogzilla_gait.train import bench

    request = bench.OptimizerBenchRequest(
        budget_sim_s=args.budget,
        episodes=args.episodes,
        json_path=args.json,
        out=args.out,
        ppo_config=args.ppo_config,
        search_config=args.search_config,
        baseline=args.baseline,
        methods=args.methods,
        randomize=args.randomize,
        seed=args.seed,
        progress=not args.no_progress,
    )
    return bench.run(request, command_line())
