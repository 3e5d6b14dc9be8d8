"""Debian packages that tests need, installed by the tests themselves when missing.

The README's test command (`make test`) must work on a fresh machine, where nothing but
Python may be there: a test that needs a system program installs it with apt-get (as
root) instead of skipping. Only where apt-get cannot run does the caller skip, saying why.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from typing import Optional, Tuple

_updated = False


def apt_install(*packages: str) -> Optional[str]:
    """Install ``packages`` with apt-get; None on success, else why it was not possible."""
    global _updated
    if not shutil.which("apt-get"):
        return "apt-get is not available"
    if os.geteuid() != 0:
        return "installing Debian packages needs root"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    if not _updated:
        subprocess.run(["apt-get", "update", "-q"], env=env, capture_output=True, check=False)
        _updated = True
    done = subprocess.run(
        ["apt-get", "install", "-y", "-q", "--no-install-recommends", *packages],
        env=env,
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        return f"apt-get install {' '.join(packages)} failed: {done.stderr.strip()[-500:]}"
    return None


def find_or_install(program: str, package: str, *alternatives: str) -> Tuple[Optional[str], str]:
    """The path of ``program`` (or an alternative name), installing ``package`` if needed.

    Returns ``(path, "")``, or ``(None, why)`` when it is missing and could not be installed.
    """

    def find() -> Optional[str]:
        for name in (program, *alternatives):
            path = shutil.which(name)
            if path:
                return path
        return None

    path = find()
    if path:
        return path, ""
    why = apt_install(package)
    path = find()
    return (path, "") if path else (None, why or f"{package} installed no {program}")
