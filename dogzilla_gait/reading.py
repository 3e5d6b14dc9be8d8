"""Reading the project's files: a missing or malformed one is a user error, not a traceback.

The reading half of :mod:`dogzilla_gait.atomic`: every reader of a config, gait file,
calibration or run artifact opens it through here, so each failure raises the caller's
:class:`~dogzilla_gait.errors.DogzillaError` subclass with the path, the cause and the
caller's fix. Runs on the robot's Python 3.8 (standard library only).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, Type, Union

from dogzilla_gait.errors import DogzillaError

PathLike = Union[str, Path]


def read_text(path: PathLike, what: str, error: Type[DogzillaError], fix: str) -> str:
    """The UTF-8 text of ``path``.

    Args:
        path: the file.
        what: what the file is, for the message (``"gait file"``).
        error: the error class to raise.
        fix: what the user should do when the file cannot be read.

    Raises:
        error: the file is missing or unreadable (the message names it and why).
    """
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror or exc}", fix) from None


def parse_json(text: str, where: PathLike, error: Type[DogzillaError], fix: str) -> Any:
    """The JSON document in ``text`` (read from ``where``).

    Raises:
        error: the text is not JSON.
    """
    try:
        return json.loads(text)
    except ValueError as exc:
        raise error(f"{where} is not valid JSON: {exc}", fix) from None


def read_json_object(
    path: PathLike, what: str, error: Type[DogzillaError], fix_missing: str, fix_bad: str
) -> Dict[str, Any]:
    """The JSON object in ``path``.

    Args:
        path: the file.
        what: what the file is, for the message.
        error: the error class to raise.
        fix_missing: the fix when the file cannot be read.
        fix_bad: the fix when it is not JSON, or its document is not an object.

    Raises:
        error: the file is missing, unreadable, not JSON, or not an object.
    """
    doc = parse_json(read_text(path, what, error, fix_missing), path, error, fix_bad)
    if not isinstance(doc, dict):
        raise error(f"{path} is not a JSON object", fix_bad)
    return doc
