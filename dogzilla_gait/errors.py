"""Project exceptions: errors a user can cause, each with a one-line cause and a fix.

The CLI prints these without a traceback and exits non-zero.
"""

from __future__ import annotations


class DogzillaError(Exception):
    """Base class of every error a user can cause.

    Args:
        cause: what is wrong, in one line.
        fix: what the user should do about it.
    """

    exit_code = 2

    def __init__(self, cause: str, fix: str = "") -> None:
        self.cause = cause
        self.fix = fix
        super().__init__(cause if not fix else f"{cause} (fix: {fix})")


class ConfigError(DogzillaError):
    """A configuration file or value is invalid."""


class ParameterError(DogzillaError, ValueError):
    """A gait parameter is outside its allowed range."""


class UnreachableError(DogzillaError, ValueError):
    """A foot target lies outside the leg's reachable workspace."""


class ArtifactError(DogzillaError):
    """A file the program reads (gait file, run directory, model) is missing or corrupt."""


class LinkError(DogzillaError):
    """The serial link to the robot failed (port missing, timeout, garbled replies)."""


class SafetyError(DogzillaError):
    """Sending this to the robot could hurt it; nothing was sent."""
