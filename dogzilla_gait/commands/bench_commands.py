"""``dogzilla-gait bench commands``: the command policy against a grid table at equal budget
in held-out worlds (the bench itself: :mod:`dogzilla_gait.train.command_bench`)."""

from __future__ import annotations

import argparse

from dogzilla_gait.commands.shared import command_line
from dogzilla_gait.train import command_bench  # no simulator: the bench's defaults


def configure_bench_commands(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench commands``."""
    parser.add_argument(
        "--budget",
        type=float,
        default=command_bench.FULL_BUDGET_S,
        metavar="SIM_S",
        help=f"simulated seconds per learner and seed (default {command_bench.FULL_BUDGET_S:.0f})",
    )
    parser.add_argument("--seeds", type=int, default=3, help="training seeds (default 3)")
    parser.add_argument("--commands", type=int, default=50, help="held-out commands (default 50)")
    parser.add_argument(
        "--half-cycles", type=int, default=20, help="held-out episode length (default 20: 3 s)"
    )
    parser.add_argument(
        "--worlds",
        default=",".join(command_bench.WORLDS),
        help="comma-separated world kinds scored",
    )
    parser.add_argument("--grid-config", default="configs/steer.yaml", help="steering search")
    parser.add_argument("--policy-config", default="configs/commands.yaml", help="policy config")
    parser.add_argument("--json", help="write the table, per-seed and per-episode numbers here")
    parser.add_argument("--out", help="directory for the runs (default runs/commands-bench-<time>)")
    parser.add_argument(
        "--short",
        action="store_true",
        help="a small grid and PPO batch, 3 commands of 6 half cycles, a 60 s budget, one "
        "seed: a pipeline check, not a measurement",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress lines")


def run_bench_commands(args: argparse.Namespace) -> int:
    """The command policy against a grid table at equal budget in held-out worlds."""
    short = bool(args.short)
    given = {"budget_sim_s": args.budget, "seeds": args.seeds, "commands": args.commands}
    given["half_cycles"] = args.half_cycles
    if short:  # the short run's sizes, where the flags were left at their defaults
        defaults = command_bench.CommandBenchRequest()
        for key, value in command_bench.SHORT_SIZES.items():
            if given[key] == getattr(defaults, key):
                given[key] = value
    request = command_bench.CommandBenchRequest(
        **given,
        worlds=tuple(w.strip() for w in args.worlds.split(",") if w.strip()),
        grid_config=args.grid_config,
        policy_config=args.policy_config,
        out=args.out,
        json_path=args.json,
        short=short,
        progress=not args.no_progress,
    )
    return command_bench.run(request, command_line())
