"""Reading the JSON-lines logs that ``dogzilla-gait calibrate`` writes (every mode)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, Iterator, Tuple


def log_records(log: Path) -> Iterator[Tuple[int, str, Dict[str, Any]]]:
    """``(line number, "file:line", record)`` of every line of a calibration log, in order.

    Raises:
        ArtifactError: a line that is not JSON (a truncated log) or not a JSON object.
    """
    from dogzilla_gait.errors import ArtifactError

    for number, line in enumerate(log.read_text(encoding="utf-8").splitlines(), start=1):
        where = f"{log}:{number}"
        try:
            record = json.loads(line)
        except ValueError:
            raise ArtifactError(
                f"{where} is not JSON (a truncated log?)", "record the session again"
            ) from None
        if not isinstance(record, dict):
            raise ArtifactError(f"{where} is not a record", "give the log as calibrate wrote it")
        yield number, where, record
