"""Command-line arguments that several commands share, each declared once.

A shared flag's type, default, action and metavar live in :data:`SHARED`; a command adds it
with :func:`add` and its own help text, which says what the flag means for that command.
Groups that always travel together (a JSON output and the ``--force`` that may replace it;
a study's name and storage) have one function each.

Standard library only (Python 3.8): ``deploy`` uses it on the robot.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Dict, Optional

from dogzilla_gait.errors import ArtifactError, ConfigError, ParameterError

# The thesis' gait, the baseline every comparison places beside its results.
BASELINE_GAIT = "configs/gaits/thesis.json"

# How each shared flag parses; the help text comes from the command that adds it.
SHARED: Dict[str, Dict[str, Any]] = {
    # a robot session (deploy, calibrate)
    "--port": {"help": "serial port or pyserial URL (robot: /dev/ttyAMA0)"},
    "--timeout": {"type": float, "default": 0.5, "help": "read timeout, s"},
    "--min-battery": {"type": int, "help": "refuse below this, %%"},
    "--dry-run": {"action": "store_true"},
    # episodes in the simulator (evaluate, convergence, benches)
    "--seed": {"type": int, "default": 0},
    "--episodes": {"type": int, "default": 1},
    "--cycles": {"type": int},
    "--target-speed": {"type": float, "action": "append"},
    "--physics-timestep": {"type": float, "metavar": "S"},
    "--randomize": {"action": "store_true"},
    "--wire": {"action": "store_true"},
    "--sim": {"action": "store_true"},
    "--baseline": {"default": BASELINE_GAIT, "help": "baseline gait file"},
    # a training run's saved policies (export, bench policy)
    "--model": {"choices": ("auto", "best", "last"), "default": "auto"},
    # outputs
    "--json": {},
    "--force": {"action": "store_true", "help": "replace an existing --json file"},
    "--no-progress": {"action": "store_true", "help": "no progress bar"},
}


def add(
    parser: argparse.ArgumentParser, flag: str, help: Optional[str] = None, **changes: Any
) -> None:
    """Add the shared ``flag`` to ``parser``.

    Args:
        parser: the command's parser (or an argument group of it).
        flag: a key of :data:`SHARED`.
        help: what the flag means for this command (default: the shared text).
        **changes: argparse options that differ for this command (e.g. ``default``).
    """
    options = dict(SHARED[flag])
    if help is not None:
        options["help"] = help
    options.update(changes)
    parser.add_argument(flag, **options)


def add_json_output(parser: argparse.ArgumentParser, what: str) -> None:
    """``--json`` (write ``what`` to a JSON file) and the ``--force`` that may replace it."""
    add(parser, "--json", f"write {what} to this JSON file")
    add(parser, "--force")


def check_json_output(args: argparse.Namespace) -> None:
    """Refuse, before any work, a ``--json`` file that exists without ``--force``.

    Raises:
        ArtifactError: the file exists and ``--force`` was not given.
    """
    if args.json and Path(args.json).exists() and not args.force:
        raise ArtifactError(f"{args.json} exists already", "choose another path or pass --force")


def require_positive(flag: str, value: int) -> None:
    """Refuse a count flag below 1.

    Raises:
        ParameterError: ``value`` is below 1.
    """
    if value < 1:
        raise ParameterError(f"{flag} = {value} must be at least 1", f"give a positive {flag}")


def check_episode_args(args: argparse.Namespace, example_cycles: int) -> None:
    """Refuse ``--cycles`` below 2 (a speed needs a cycle after the first) or ``--episodes``
    below 1; the fix suggests ``example_cycles`` (the command's default).

    Raises:
        ConfigError: either is too small.
    """
    if args.cycles < 2 or args.episodes < 1:
        raise ConfigError(
            "--cycles must be >= 2 and --episodes >= 1", f"use e.g. --cycles {example_cycles}"
        )
