"""Stopping a long run cleanly: a flag the signal handler sets and the loops read.

Ctrl-C (SIGINT) inside :func:`stop_on_sigint` asks the running job to stop at the next
env step or trial; a second Ctrl-C aborts at once.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from typing import Any, Iterator


class StopFlag:
    """Set by a signal handler (or a test); training stops at the next env step."""

    def __init__(self) -> None:
        self.requested = False
        self.reason = ""

    def request(self, reason: str) -> None:
        self.requested = True
        self.reason = reason


@contextlib.contextmanager
def stop_on_sigint(stop: Any, what: str) -> Iterator[None]:
    """While inside, the first SIGINT sets ``stop``; the second raises KeyboardInterrupt."""

    def handler(signum: int, frame: Any) -> None:
        if stop.requested:
            raise KeyboardInterrupt
        stop.request("signal")
        print(
            f"\ninterrupt: {what} (Ctrl-C again to abort without saving)",
            file=sys.stderr,
            flush=True,
        )

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
