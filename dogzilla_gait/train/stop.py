"""Stopping a long run cleanly: a flag the signal handler sets and the loops read."""

from __future__ import annotations


class StopFlag:
    """Set by a signal handler (or a test); training stops at the next env step."""

    def __init__(self) -> None:
        self.requested = False
        self.reason = ""

    def request(self, reason: str) -> None:
        self.requested = True
        self.reason = reason
