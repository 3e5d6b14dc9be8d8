"""Progress on stderr while a long evaluation runs: a tqdm bar, or a rich spinner.

Both show only when stderr is a terminal and do nothing without their library, so a piped
or logged run prints its results alone.
"""

from __future__ import annotations

import sys
from typing import Any


class Progress:
    """A tqdm bar on stderr (only when stderr is a terminal), or nothing without tqdm."""

    def __init__(self, total: int, desc: str, enabled: bool = True, unit: str = "cycle") -> None:
        self._bar = None
        if not enabled:
            return
        try:
            from tqdm.auto import tqdm
        except ImportError:
            return
        self._bar = tqdm(total=total, desc=desc, unit=unit, leave=False, disable=None)

    def update(self, n: int = 1) -> None:
        if self._bar is not None:
            self._bar.update(n)

    def set_description(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_description(text)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


class Spinner:
    """A rich spinner with elapsed time on stderr while one long call runs (terminal only)."""

    def __init__(self, text: str) -> None:
        self.text = text
        self._progress: Any = None

    def __enter__(self) -> Spinner:
        if not sys.stderr.isatty():
            return self
        try:
            from rich.console import Console
            from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
        except ImportError:
            return self
        self._progress = Progress(
            SpinnerColumn(),
            TextColumn(self.text),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        self._progress.start()
        self._progress.add_task(self.text, total=None)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._progress is not None:
            self._progress.stop()
