"""Atomic file writes: a temporary file beside the target, renamed onto it when complete.

Every artifact of the project (gait files, run directories, figures, videos) is written
this way, so a reader or a crash never sees half a file; and an output folder whose command
fails before its work is removed again (:func:`undone_on_error`). Runs on the robot's
Python 3.8.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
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


@contextlib.contextmanager
def undone_on_error(path: Union[str, Path]) -> Iterator[Path]:
    """If the block raises, put the directory ``path`` back as it was before the block.

    A command makes its output folder, writes its first files (config, run record) and
    opens what can still refuse it (a storage, an env, a model) before its work starts.
    A failure there must not leave a half-made folder, which the retry would refuse as
    existing. On an exception, every entry the block added to ``path`` is removed, then
    ``path`` and its parents if the block made them; what was there before stays.
    """
    p = Path(path)
    absent = [d for d in (p, *p.parents) if not d.exists()]  # deepest first
    before = set(os.listdir(p)) if p.is_dir() else set()
    try:
        yield p
    except BaseException:
        added = set(os.listdir(p)) - before if p.is_dir() else set()
        for name in added:
            entry = p / name
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink()
        for d in absent:
            try:
                d.rmdir()
            except OSError:  # never made, or not empty: someone else wrote there meanwhile
                break
        raise
