"""``dogzilla-gait bench robustness``: residual PPO, the CMA-ES gait and per-cycle PPO in
held-out disturbed worlds (the bench itself: :mod:`dogzilla_gait.train.robustness`)."""

from __future__ import annotations

import argparse

from dogzilla_gait.commands.shared import command_line
from dogzilla_gait.train import robustness  # numpy only: the bench's defaults


def configure_bench_robustness(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench robustness``."""
    parser.add_argument(
        "--seeds", type=int, default=3, help="training seeds per method (>= 3; default 3)"
    )
    parser.add_argument(
        "--budget",
        type=float,
        default=1200.0,
        metavar="SIM_SECONDS",
        help="simulated seconds each method may consume per seed (default 1200)",
    )
    parser.add_argument(
        "--json", help="write the table, per-seed and per-episode numbers to this JSON file"
    )
    parser.add_argument(
        "--out", help="directory for the methods' runs (default runs/robustness-<time>)"
    )
    parser.add_argument(
        "--methods",
        default=",".join(robustness.METHODS),
        help="comma-separated subset of " + ", ".join(robustness.METHODS),
    )
    parser.add_argument(
        "--speeds",
        type=float,
        nargs="+",
        default=list(robustness.SPEEDS_MPS),
        help="target speeds, m/s",
    )
    parser.add_argument(
        "--duration", type=float, default=robustness.DURATION_S, help="held-out episode length, s"
    )
    parser.add_argument(
        "--residual-config", default="configs/residual.yaml", help="residual PPO config"
    )
    parser.add_argument("--ppo-config", default="configs/ppo.yaml", help="per-cycle PPO config")
    parser.add_argument(
        "--search-config", default="configs/search.yaml", help="CMA-ES search config"
    )
    parser.add_argument(
        "--short",
        action="store_true",
        help=f"three worlds ({', '.join(robustness.SHORT_WORLDS)}) and a small PPO batch: a "
        "pipeline check, not a measurement",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run_bench_robustness(args: argparse.Namespace) -> int:
    """Residual PPO, CMA-ES gait, per-cycle PPO in held-out disturbed worlds."""
    request = robustness.RobustnessBenchRequest(
        seeds=args.seeds,
        budget_sim_s=args.budget,
        json_path=args.json,
        out=args.out,
        methods=args.methods,
        speeds_mps=tuple(args.speeds),
        duration_s=args.duration,
        residual_config=args.residual_config,
        ppo_config=args.ppo_config,
        search_config=args.search_config,
        short=args.short,
        progress=not args.no_progress,
    )
    return robustness.run(request, command_line())
