"""Atomic file writes: a temporary file beside the target, renamed onto it when complete.

Every artifact of the project (gait files, run directories, figures, videos) is written
this way, so a reader or a crash never sees half a file. Runs on the robot's Python 3.8.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator, Union

from dogzilla_gait.errors import ArtifactError


def current_umask() -> int:
    """The process umask (read without changing it for longer than a call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: Union[str, Path]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds.

    The temporary name keeps ``path``'s suffix, so writers that add a missing suffix or
    pick a format by it (SB3's ``save``, matplotlib, PIL) write exactly there. The file
    gets the mode ``open()`` would give, not ``mkstemp``'s private 0600. On any error the
    temporary file is removed and ``path`` is left as it was.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.stem}.", suffix=f".tmp{p.suffix}", dir=str(p.parent))
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, p)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text_atomic(path: Union[str, Path], text: str) -> Path:
    """Write a text file atomically (replacing it)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json_atomic(path: Union[str, Path], doc: Any, overwrite: bool = False) -> Path:
    """Write JSON (2-space indent, keys in the order given) atomically.

    Raises:
        ArtifactError: the file exists and ``overwrite`` is False.
    """
    p = Path(path)
    if p.exists() and not overwrite:
        raise ArtifactError(f"{p} exists already", "choose another path or pass --force")
    return write_text_atomic(p, json.dumps(doc, indent=2, sort_keys=False) + "\n")
