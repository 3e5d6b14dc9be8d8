"""What the commands that make run directories share: the command line of the run record,
the ``--set`` and ``--calibration`` flags, and the exit code of a run stopped by Ctrl-C.

Ctrl-C (SIGINT) asks a running job to stop at the next env step or trial; it then saves a
resumable state and the command exits with :data:`EXIT_INTERRUPTED`.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import List, Optional

from dogzilla_gait.errors import ConfigError

EXIT_INTERRUPTED = 130


def command_line() -> str:
    """The command as typed (shell-quoted), for the run record."""
    return " ".join(shlex.quote(a) for a in ["dogzilla-gait", *sys.argv[1:]])


def add_set_argument(parser: argparse.ArgumentParser, example: str) -> None:
    """The repeatable ``--set KEY=VALUE`` config override every config command takes."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override a config key, e.g. --set {example} (repeatable)",
    )


def add_calibration_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--calibration F``: the model of this robot (the env's ``calibration``)."""
    parser.add_argument(
        "--calibration",
        metavar="F.json",
        help=f"{what} the model of this robot (a file from dogzilla-gait fit; sets"
        " env.calibration): the model hash names it, randomised worlds centre on it",
    )


def calibration_overrides(calibration: Optional[str], resuming: bool) -> List[str]:
    """``--calibration F`` as the config override ``env.calibration=F`` (the file checked).

    Raises:
        ConfigError: with a resumed run (it keeps the model it started on), or a file that
            is not a calibration.
    """
    if not calibration:
        return []
    if resuming:
        raise ConfigError(
            "--calibration with --resume: a resumed run keeps the model it started on",
            "drop --calibration, or start a new run with it",
        )
    from dogzilla_gait.policies.calibration import load_calibration

    load_calibration(calibration)  # a bad file: one line, before any folder is made
    return [f"env.calibration={Path(calibration).resolve()}"]
