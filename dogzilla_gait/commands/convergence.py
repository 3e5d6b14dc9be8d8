"""``dogzilla-gait convergence``: is a gait file's speed a fact about the robot or about
the solver? Every row re-evaluated with the numerics changed
(:mod:`dogzilla_gait.evaluation.convergence`); exit 1 when one is not trustworthy.
"""

from __future__ import annotations

import argparse

from dogzilla_gait.arguments import (
    add,
    add_json_output,
    check_episode_args,
    check_json_output,
)


def configure_convergence(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait convergence``."""
    parser.add_argument("gait", help="a gait file (JSON); every row of its table is checked")
    add(parser, "--target-speed", "check only the row for this speed (m/s); repeat for several")
    add(parser, "--physics-timestep", "baseline physics timestep, s (default: the model's 0.002)")
    add(parser, "--cycles", "gait cycles per run (default 8)", default=8)
    add(parser, "--episodes", "episodes per run")
    add(parser, "--seed", "first episode seed")
    add_json_output(parser, "the verdicts")


def run_convergence(args: argparse.Namespace) -> int:
    """Check every row of a gait file; exit 1 when one is not trustworthy."""

    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.envs.physics import check_timestep
    from dogzilla_gait.evaluation.convergence import check_convergence, report_lines
    from dogzilla_gait.policies.gait_file import load_gait_file

    check_episode_args(args, example_cycles=8)
    check_json_output(args)
    dt = check_timestep(args.physics_timestep, "--physics-timestep")
    gait = load_gait_file(args.gait)
    speeds = args.target_speed or gait.speeds or [0.10]
    env_kwargs = {"control_period_s": gait.sample_period_s, "physics_timestep_s": dt}
    verdicts = []
    for speed in speeds:
        verdict = check_convergence(
            gait.params_for_speed(speed),
            speed,
            env_kwargs,
            episodes=args.episodes,
            seed=args.seed,
            cycles=args.cycles,
        )
        for line in report_lines(verdict):
            print(line)
        verdicts.append(verdict)
    trusted = all(v["trustworthy"] for v in verdicts)
    if args.json:
        doc = {"gait_file": str(args.gait), "trustworthy": trusted, "per_speed": verdicts}
        write_json_atomic(args.json, doc, overwrite=args.force)
        print(f"wrote {args.json}")
    return 0 if trusted else 1
