"""``drive``'s keyboard: the keys, what each asks, the terminal in key-at-a-time mode, and
the status line.

:func:`parse_keys` turns the bytes a terminal sends into key names (pure: arrow keys come
as the escape sequences ``ESC [ A`` .. ``ESC [ D``). :func:`key_mode` puts the terminal
in a mode that hands over every key at once, without echo, and with Ctrl-C a key rather
than a signal (so it stops the robot through the same way out as ``q``, only without the
ramp), and restores the terminal on every way out of the ``with``. :func:`redraw` writes
the one status line in place.
"""

from __future__ import annotations

import contextlib
import os
import select
import sys
import termios
from typing import Dict, Iterator, List, Tuple

# key name -> (axis index into (vx, vy, wz), node steps); "stop" and "quit" are actions.
KEY_STEPS: Dict[str, Tuple[int, int]] = {
    "w": (0, 1), "up": (0, 1), "s": (0, -1), "down": (0, -1),
    "a": (2, 1), "left": (2, 1), "d": (2, -1), "right": (2, -1),
    "z": (1, 1), "c": (1, -1),
}  # fmt: skip
ACTIONS: Dict[str, str] = {" ": "stop", "q": "quit", "Q": "quit", "\x03": "interrupt"}
ARROWS = {"A": "up", "B": "down", "C": "right", "D": "left"}
HELP = (
    "keys: w / up and s / down step vx forward and back, a / left and d / right step the"
    " yaw rate left and right, z and c side-step left and right (one table node, or one"
    " step of the policy's command box, per key), space stops (zero command, still"
    " standing), q ramps out, stops and stands, Ctrl-C stops and stands at once"
)


def parse_keys(data: bytes) -> List[str]:
    """Key names in ``data``: letters and space as themselves, arrows as up/down/left/right,
    Ctrl-C as ``"\\x03"``; anything else is dropped."""
    text = data.decode("latin-1")
    keys: List[str] = []
    i = 0
    while i < len(text):
        ch = text[i]
        if ch == "\x1b" and text[i + 1 : i + 2] in ("[", "O") and i + 2 < len(text):
            arrow = ARROWS.get(text[i + 2])
            if arrow is not None:
                keys.append(arrow)
            i += 3
            continue
        if ch in KEY_STEPS or ch in ACTIONS:
            keys.append(ch)
        i += 1
    return keys


def read_keys(fd: int) -> List[str]:
    """The keys typed since the last call (never blocks). A terminal that has gone (end of
    file, or EIO after a hang-up) reads as ``q``: the robot ramps out, stops and stands."""
    data = b""
    try:
        while select.select([fd], [], [], 0)[0]:
            chunk = os.read(fd, 64)
            if not chunk:
                return parse_keys(data) + ["q"]
            data += chunk
    except OSError:
        return parse_keys(data) + ["q"]
    return parse_keys(data)


@contextlib.contextmanager
def key_mode(fd: int) -> Iterator[None]:
    """The terminal on ``fd`` hands over each key at once, unechoed, Ctrl-C as a key;
    restored on every way out."""
    saved = termios.tcgetattr(fd)
    mode = termios.tcgetattr(fd)
    mode[3] &= ~(termios.ICANON | termios.ECHO | termios.ISIG)  # lflag
    mode[6][termios.VMIN] = 0
    mode[6][termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, mode)
    try:
        yield
    finally:
        termios.tcsetattr(fd, termios.TCSANOW, saved)


def redraw(line: str) -> None:
    """The status line, redrawn in place; a terminal that has gone is not an error."""
    try:
        sys.stdout.write("\r" + line + "\x1b[K")
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
