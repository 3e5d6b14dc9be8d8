"""The ``dogzilla-gait`` command line.

Each sub-command lives in the part of the package it belongs to, in a ``commands`` module
that exposes ``configure_<name>(parser)`` and ``run_<name>(args) -> int``; every one is
declared below, and one that cannot be found is an error, not a missing command. Those
modules import heavy libraries (MuJoCo, torch, ...) inside ``run_*`` only, so ``--help``
and the robot-side commands start fast and work without them.

This module is the top layer: where a lower layer needs something from a higher one (the
emulator's simulated body), it is built here and handed in (:data:`HANDED_IN`).

Errors a user can cause (:class:`dogzilla_gait.errors.DogzillaError`) are printed as one
line with their fix, without a traceback, and exit non-zero.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import sys
from typing import Any, Callable, Dict, List, Optional, Tuple

from dogzilla_gait.errors import ConfigError, DogzillaError

# name -> (module, help). The module defines configure_<name> and run_<name>.
COMMANDS: Dict[str, Tuple[str, str]] = {
    "analyze": ("dogzilla_gait.evaluation.analyze", "reproduce the thesis' design figures"),
    "evaluate": ("dogzilla_gait.evaluation.commands", "evaluate a gait file or a trained run"),
    "train": ("dogzilla_gait.train.commands", "train a PPO agent"),
    "search": ("dogzilla_gait.train.commands", "direct parameter search (Optuna)"),
    "tune": ("dogzilla_gait.train.scale_commands", "tune PPO hyperparameters (Optuna)"),
    "study": ("dogzilla_gait.train.scale_commands", "inspect a shared Optuna study"),
    "export": ("dogzilla_gait.evaluation.export", "export a run's deployable gait file"),
    "deploy": ("dogzilla_gait.deploy.commands", "replay a gait on the robot"),
    "emulate": ("dogzilla_gait.deploy.commands", "run a virtual DOGZILLA on a pty"),
    "calibrate": ("dogzilla_gait.deploy.calibrate", "log a lifted robot's foot/servo pairs"),
    "fit": ("dogzilla_gait.identify.commands", "fit a calibration file to calibrate logs"),
}

# bench target -> (module, help); the module defines configure_bench_<t> and run_bench_<t>.
BENCHES: Dict[str, Tuple[str, str]] = {
    "ik": ("dogzilla_gait.evaluation.analyze", "vectorised IK against least squares"),
    "env": ("dogzilla_gait.envs.commands", "env physics steps/s against raw mj_step"),
    "optimizers": ("dogzilla_gait.train.commands", "PPO, CMA-ES, random, baseline"),
    "kinematics": ("dogzilla_gait.identify.commands", "kinematic calibration: hidden truths found"),
}


def _sim_body(**kwargs: Any) -> Any:
    """The emulator's MuJoCo body (``emulate --sim``); deploy itself imports no simulator."""
    try:
        from dogzilla_gait.envs.emulated_body import SimBody
    except ImportError as exc:
        raise ConfigError(
            f"--sim needs the MuJoCo model dogzilla_gait.envs.model, which cannot be "
            f"imported here ({exc})",
            "install the sim extra (pip install -e '.[sim]') or run without --sim",
        ) from None
    return SimBody(**kwargs)


# command -> keyword arguments its run_<name> is called with: objects from a higher layer.
HANDED_IN: Dict[str, Dict[str, Any]] = {"emulate": {"sim_body": _sim_body}}


def _lookup(module_name: str, attr: str) -> Callable:
    """A declared command's function; a missing module or name raises (never skipped)."""
    return getattr(importlib.import_module(module_name), attr)


def _add_command(sub: Any, name: str, module_name: str, help_text: str, suffix: str) -> None:
    """Add sub-command ``name``: ``configure_<suffix>`` and ``run_<suffix>`` of its module."""
    configure = _lookup(module_name, f"configure_{suffix}")
    runner = _lookup(module_name, f"run_{suffix}")
    if name in HANDED_IN:
        runner = functools.partial(runner, **HANDED_IN[name])
    cmd = sub.add_parser(name, help=help_text, description=help_text)
    configure(cmd)
    cmd.set_defaults(_run=runner)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every declared sub-command."""
    parser = argparse.ArgumentParser(
        prog="dogzilla-gait",
        description="Gait optimiser for the Yahboom DOGZILLA S1: train, evaluate, deploy.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module_name, help_text) in COMMANDS.items():
        _add_command(sub, name, module_name, help_text, name.replace("-", "_"))
    bench = sub.add_parser("bench", help="benchmarks that print speed ratios")
    bench_sub = bench.add_subparsers(dest="bench", metavar="TARGET")
    bench_sub.required = True
    for name, (module_name, help_text) in BENCHES.items():
        _add_command(bench_sub, name, module_name, help_text, f"bench_{name}")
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
