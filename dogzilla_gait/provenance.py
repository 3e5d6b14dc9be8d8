"""Where a number was made: the commit, the date, the machine and the library versions.

Run records (``run.json``) and benchmark results (``bench ... --json``) carry the same
provenance, so a table in ``docs/results/`` can say what produced it. Standard library
only: any layer may import it.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any, Dict, Optional

REPO_ROOT = Path(__file__).resolve().parents[1]
BENCH_KIND = "dogzilla-gait/bench"

# The libraries a run's numbers depend on.
_VERSIONED = (
    "dogzilla-gait",
    "numpy",
    "mujoco",
    "gymnasium",
    "stable-baselines3",
    "torch",
    "optuna",
)


def git_revision(root: Path = REPO_ROOT) -> Dict[str, Any]:
    """The commit and whether the tree had uncommitted changes (None outside a checkout)."""

    def git(*args: str) -> Optional[str]:
        try:
            out = subprocess.run(
                ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip()

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def versions() -> Dict[str, Optional[str]]:
    """Versions of Python and of the libraries a run's numbers depend on (None: absent)."""
    from importlib import metadata

    out: Dict[str, Optional[str]] = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def machine() -> Dict[str, Any]:
    """The machine: platform, CPU count and the load average when asked (None where the
    platform has none), since a timing means little without the load beside it."""
    try:
        load: Optional[list] = [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        load = None
    return {
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "hostname": platform.node(),
        "load_average": load,
    }


def now_iso() -> str:
    """The local time, ISO 8601 to the second, with its UTC offset."""
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def bench_record(
    name: str, results: Any, passed: int, total: int, criterion: str
) -> Dict[str, Any]:
    """The JSON document of one benchmark run: its results with their provenance.

    Args:
        name: the benchmark (``"servos"`` for ``bench servos``).
        results: plain data, the benchmark's rows.
        passed: how many of the ``total`` cases met ``criterion``.
        total: the number of cases judged.
        criterion: what a case must meet to pass, in words with its bounds.
    """
    return {
        "schema_version": 1,
        "kind": BENCH_KIND,
        "bench": name,
        "command": " ".join(["dogzilla-gait"] + sys.argv[1:]),
        "git": git_revision(),
        "date": now_iso(),
        "machine": machine(),
        "versions": versions(),
        "criterion": criterion,
        "passed": int(passed),
        "total": int(total),
        "pass_rate": (passed / total) if total else None,
        "results": results,
    }
