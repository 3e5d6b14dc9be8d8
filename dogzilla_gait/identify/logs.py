"""Reading the JSON-lines logs that ``dogzilla-gait calibrate`` writes (every mode)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, Iterator, Tuple


def log_records(
    log: Path, again: str = "record the session again"
) -> Iterator[Tuple[int, str, Dict[str, Any]]]:
    """``(line number, "file:line", record)`` of every line of a JSON-lines log, in order.

    Used for the logs of ``calibrate`` and of ``deploy --log``; ``again`` is the fix for a
    log that cannot be read.

    Raises:
        ArtifactError: a line that is not JSON (a truncated log) or not a JSON object.
    """
    from dogzilla_gait.errors import ArtifactError

    for number, line in enumerate(log.read_text(encoding="utf-8").splitlines(), start=1):
        where = f"{log}:{number}"
        try:
            record = json.loads(line)
        except ValueError:
            raise ArtifactError(f"{where} is not JSON (a truncated log?)", again) from None
        if not isinstance(record, dict):
            raise ArtifactError(f"{where} is not a record", again)
        yield number, where, record
