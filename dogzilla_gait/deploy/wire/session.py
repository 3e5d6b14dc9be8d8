"""The signals that end a session on the robot's Pi, and the exception they become.

An ssh session that drops sends SIGHUP, Ctrl-C SIGINT, Ctrl-\\ SIGQUIT, ``kill``
SIGTERM: :class:`~dogzilla_gait.deploy.wire.driver.Dogzilla` turns each into
:class:`SessionEnded` so that its way out stops the robot. SIGKILL and power loss cannot be
caught; the robot then holds the last pose it was sent.
"""

from __future__ import annotations

import signal
from typing import Dict, List

# The signals that end a session on the Pi, and what they mean to the user.
SESSION_SIGNALS: Dict[str, str] = {
    "SIGHUP": "hang-up: the terminal or ssh session closed",
    "SIGINT": "Ctrl-C",
    "SIGQUIT": "Ctrl-\\",
    "SIGTERM": "terminated",
}


def session_signals() -> List[int]:
    """The catchable signals that end a session, those this platform has."""
    return [getattr(signal, name) for name in SESSION_SIGNALS if hasattr(signal, name)]


def signal_text(signum: int) -> str:
    """``SIGHUP (hang-up: the terminal or ssh session closed)``."""
    name = signal.Signals(signum).name
    meaning = SESSION_SIGNALS.get(name)
    return f"{name} ({meaning})" if meaning else name


class SessionEnded(KeyboardInterrupt):
    """A signal ended the session (SIGHUP, SIGINT, SIGQUIT, SIGTERM).

    A KeyboardInterrupt, so code that handles Ctrl-C handles these alike.

    Attributes:
        signum: the signal.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal_text(signum))
