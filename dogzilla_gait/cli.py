"""The ``dogzilla-gait`` command line.

Each sub-command lives in the part of the package it belongs to, in a ``commands`` module
that exposes ``configure_<name>(parser)`` and ``run_<name>(args) -> int``. Those modules
import heavy libraries (MuJoCo, torch, ...) inside ``run_*`` only, so ``--help`` and the
robot-side commands start fast and work without them.

Errors a user can cause (:class:`dogzilla_gait.errors.DogzillaError`) are printed as one
line with their fix, without a traceback, and exit non-zero.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Callable, Dict, List, Optional, Tuple

from dogzilla_gait.errors import DogzillaError

# name -> (module, help). The module defines configure_<name> and run_<name>.
COMMANDS: Dict[str, Tuple[str, str]] = {
    "analyze": ("dogzilla_gait.policies.commands", "reproduce the thesis' design figures"),
    "evaluate": ("dogzilla_gait.envs.commands", "evaluate a gait file or a trained run"),
    "train": ("dogzilla_gait.train.commands", "train a PPO agent"),
    "search": ("dogzilla_gait.train.commands", "direct parameter search (Optuna)"),
    "tune": ("dogzilla_gait.train.scale_commands", "tune PPO hyperparameters (Optuna)"),
    "study": ("dogzilla_gait.train.scale_commands", "inspect a shared Optuna study"),
    "export": ("dogzilla_gait.envs.export", "export a run's deployable gait file"),
    "deploy": ("dogzilla_gait.deploy.commands", "replay a gait on the robot"),
    "emulate": ("dogzilla_gait.deploy.commands", "run a virtual DOGZILLA on a pty"),
    "calibrate": ("dogzilla_gait.deploy.calibrate", "log a session for the robot's calibration"),
    "fit": ("dogzilla_gait.identify.commands", "fit a calibration file to calibrate logs"),
}

# bench target -> (module, help); the module defines configure_bench_<t> and run_bench_<t>.
BENCHES: Dict[str, Tuple[str, str]] = {
    "ik": ("dogzilla_gait.policies.commands", "vectorised IK against least squares"),
    "env": ("dogzilla_gait.envs.commands", "env physics steps/s against raw mj_step"),
    "optimizers": ("dogzilla_gait.train.commands", "PPO, CMA-ES, random, baseline"),
    "kinematics": ("dogzilla_gait.identify.commands", "kinematic calibration: hidden truths found"),
    "servos": ("dogzilla_gait.identify.commands", "servo calibration: hidden truths found"),
}


def _lookup(module_name: str, attr: str) -> Optional[Callable]:
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith("dogzilla_gait"):
            return None  # that part is not built yet
        raise
    return getattr(module, attr, None)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available sub-command."""
    parser = argparse.ArgumentParser(
        prog="dogzilla-gait",
        description="Gait optimiser for the Yahboom DOGZILLA S1: train, evaluate, deploy.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module_name, help_text) in COMMANDS.items():
        configure = _lookup(module_name, f"configure_{name.replace('-', '_')}")
        runner = _lookup(module_name, f"run_{name.replace('-', '_')}")
        if configure is None or runner is None:
            continue
        cmd = sub.add_parser(name, help=help_text, description=help_text)
        configure(cmd)
        cmd.set_defaults(_run=runner)
    bench = sub.add_parser("bench", help="benchmarks that print speed ratios")
    bench_sub = bench.add_subparsers(dest="bench", metavar="TARGET")
    bench_sub.required = True
    for name, (module_name, help_text) in BENCHES.items():
        configure = _lookup(module_name, f"configure_bench_{name}")
        runner = _lookup(module_name, f"run_bench_{name}")
        if configure is None or runner is None:
            continue
        cmd = bench_sub.add_parser(name, help=help_text, description=help_text)
        configure(cmd)
        cmd.set_defaults(_run=runner)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    # A headless tool: render offscreen unless the user chose a GL backend.
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except DogzillaError as exc:
        print(f"dogzilla-gait: error: {exc.cause}", file=sys.stderr)
        if exc.fix:
            print(f"  fix: {exc.fix}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("dogzilla-gait: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
