"""The ``dogzilla-gait`` command line.

Each sub-command is a module of the command layer, :mod:`dogzilla_gait.commands` (the PC
side) or :mod:`dogzilla_gait.deploy.commands` (``deploy``, ``calibrate``, ``drive``: the
robot side), that exposes ``configure_<name>(parser)`` and ``run_<name>(args) -> int``
and turns the arguments into typed requests for the library; every one is declared
below, and one that cannot be found is an error, not a missing command. Those modules
import heavy libraries (MuJoCo, torch, ...) inside ``run_*`` only, so ``--help`` and the
robot-side commands start fast and work without them.

This module is the top layer: where a lower layer needs something from a higher one (the
emulator's simulated body), it is built here and handed in (:data:`HANDED_IN`).

Errors a user can cause (:class:`dogzilla_gait.errors.DogzillaError`) are printed as one
line with their fix, without a traceback, and exit non-zero. So is a command run on an
install without the extra it needs (the robot's ``pip install .`` has numpy and pyserial
only): it names the extra before doing anything. Output piped into ``head`` or ``less``
ends quietly when the reader stops reading.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.util
import os
import sys
from typing import Any, Callable, Dict, List, Optional, Tuple

from dogzilla_gait.errors import ConfigError, DogzillaError

# name -> (module, help, extra it needs); a module name with a leading dot is one of this
# package's. The module defines configure_<name> and run_<name>.
# fmt: off
COMMANDS: Dict[str, Tuple[str, str, Optional[str]]] = {
    "analyze": (".commands.analyze", "reproduce the thesis' design figures", "sim"),
    "evaluate": (".commands.evaluate", "evaluate a gait file or a trained run", "sim"),
    "train": (".commands.train", "train a PPO agent", "train"),
    "search": (".commands.train", "direct parameter search (Optuna)", "train"),
    "pareto": (".commands.pareto", "Pareto front of speed, cost of transport and minimum"
               " margin (Optuna)", "train"),
    "tune": (".commands.tune", "tune PPO hyperparameters (Optuna)", "train"),
    "study": (".commands.tune", "inspect a shared Optuna study", "train"),
    "export": (".commands.export", "export a run's gait file and/or policy file", "train"),
    "convergence": (".commands.convergence", "re-evaluate a gait at finer timesteps and"
                    " varied contacts (is it trustworthy?)", "sim"),
    "deploy": (".deploy.commands.deploy", "replay a gait on the robot", None),
    "drive": (".deploy.commands.drive", "steer the robot from the keyboard (a steering table"
              " or a command policy)", None),
    "emulate": (".commands.emulate", "run a virtual DOGZILLA on a pty", None),
    "calibrate": (".deploy.commands.calibrate", "log a session for the robot's calibration",
                  None),
    "fit": (".commands.fit", "fit a calibration file to calibrate logs", "sim"),
    "compare": (".commands.compare", "a deploy --log run against the same commands"
                " replayed in the model", "sim"),
}
# fmt: on

# bench target -> (module, help, extra); the module defines configure_bench_<t>, run_bench_<t>.
BENCHES: Dict[str, Tuple[str, str, Optional[str]]] = {
    "ik": (".commands.bench_ik", "vectorised IK against least squares", "sim"),
    "env": (".commands.bench_env", "env physics steps/s against raw mj_step", "sim"),
    "optimizers": (".commands.bench_optimizers", "PPO, CMA-ES, random, baseline", "train"),
    "robustness": (
        ".commands.bench_robustness",
        "residual PPO, CMA-ES gait, per-cycle PPO in held-out disturbed worlds",
        "train",
    ),
    "kinematics": (".commands.fit", "kinematic calibration: hidden truths found", "sim"),
    "policy": (".commands.bench_policy", "numpy actor per tick against torch predict", "train"),
    "commands": (
        ".commands.bench_commands",
        "command policy against a grid table at equal budget in held-out worlds",
        "train",
    ),
    "top-speed": (
        ".commands.bench_top_speed",
        "highest target a gait table honestly tracks",
        "sim",
    ),
    "servos": (".commands.fit", "servo calibration: hidden truths found", "sim"),
    "sim2real": (
        ".commands.bench_sim2real",
        "calibrate, fit, search and walk drawn bench robots through the wire",
        "train",
    ),
    "train-throughput": (
        ".commands.bench_train_throughput",
        "physics steps/s inside PPO against a bare mj_step loop, two workers each",
        "train",
    ),
}

# The importable modules each extra of pyproject.toml brings (``train`` includes ``sim``),
# and so which extra a missing module belongs to.
EXTRA_MODULES: Dict[str, Tuple[str, ...]] = {
    "sim": (
        "mujoco",
        "gymnasium",
        "yaml",
        "matplotlib",
        "imageio",
        "imageio_ffmpeg",
        "tqdm",
        "scipy",
        "jinja2",
        "rich",
        "pydantic",
    ),
    "train": ("stable_baselines3", "torch", "optuna", "cmaes", "tensorboard"),
}
INCLUDED_EXTRAS: Dict[str, Tuple[str, ...]] = {"train": ("sim",)}


def _sim_body(robot: Optional[str] = None, **kwargs: Any) -> Any:
    """The emulator's MuJoCo body (``emulate --sim``; with ``--robot`` the bench robot of
    :mod:`dogzilla_gait.bench_robot`); deploy itself imports no simulator."""
    try:
        if robot is not None:
            from dogzilla_gait.bench_robot.body import make_bench_body

            return make_bench_body(robot, **kwargs)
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
    return getattr(importlib.import_module(module_name, package=__package__), attr)


def _add_command(
    sub: Any, name: str, module_name: str, help_text: str, suffix: str, extra: Optional[str]
) -> None:
    """Add sub-command ``name``: ``configure_<suffix>`` and ``run_<suffix>`` of its module,
    refused up front when the ``extra`` it needs is not installed."""
    configure = _lookup(module_name, f"configure_{suffix}")
    runner = _lookup(module_name, f"run_{suffix}")
    if name in HANDED_IN:
        runner = functools.partial(runner, **HANDED_IN[name])
    cmd = sub.add_parser(name, help=help_text, description=help_text)
    configure(cmd)
    label = f"bench {name}" if suffix.startswith("bench_") else name
    cmd.set_defaults(_run=runner, _extra=extra, _name=label)


def extra_of(module: str) -> Optional[str]:
    """The extra that installs the top-level module of ``module`` (None: not one of ours)."""
    top = module.split(".")[0]
    return next((extra for extra, mods in EXTRA_MODULES.items() if top in mods), None)


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a finder that refuses it, a half-removed package
        return False


def missing_extra_error(command: str, extra: str, module: str) -> DogzillaError:
    """The one-line error of a command whose extra is not installed."""
    return DogzillaError(
        f"{command} needs the '{extra}' extra, which this install lacks (no module {module})",
        f"in the project checkout: pip install '.[{extra}]'",
    )


def check_extra(command: str, extra: Optional[str]) -> None:
    """Refuse a command whose extra is missing before it does anything (writes no folder).

    Raises:
        DogzillaError: a module of the extra (or of an extra it includes) is not installed.
    """
    if extra is None:
        return
    for needed in (*INCLUDED_EXTRAS.get(extra, ()), extra):
        for module in EXTRA_MODULES[needed]:
            if not _importable(module):
                raise missing_extra_error(command, extra, module)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every declared sub-command."""
    parser = argparse.ArgumentParser(
        prog="dogzilla-gait",
        description="Gait optimiser for the Yahboom DOGZILLA S1: train, evaluate, deploy.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module_name, help_text, extra) in COMMANDS.items():
        _add_command(sub, name, module_name, help_text, name.replace("-", "_"), extra)
    bench = sub.add_parser("bench", help="benchmarks that print speed ratios")
    bench_sub = bench.add_subparsers(dest="bench", metavar="TARGET")
    bench_sub.required = True
    for name, (module_name, help_text, extra) in BENCHES.items():
        _add_command(
            bench_sub, name, module_name, help_text, f"bench_{name.replace('-', '_')}", extra
        )
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    # A headless tool: render offscreen unless the user chose a GL backend.
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_extra(args._name, args._extra)
        try:
            code = int(args._run(args) or 0)
        except ModuleNotFoundError as exc:
            # A module of an extra imported deeper than the up-front check looks (e.g. a
            # flag's optional path): the same one line, not a traceback.
            extra = extra_of(exc.name or "")
            if extra is None:
                raise
            raise missing_extra_error(args._name, extra, exc.name or "?") from None
        sys.stdout.flush()  # a closed pipe shows here, inside the handler below
        return code
    except BrokenPipeError:
        # The reader (head, less) stopped reading: that ends the output, not an error.
        # Point stdout at devnull so the interpreter's final flush does not fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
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
