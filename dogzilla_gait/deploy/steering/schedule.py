"""What a steered deploy is asked: command segments, and the gait file that walks them (pure).

A schedule is a list of :class:`Segment` (a body twist held for a time), from the command
line (``--vx --vy --yaw-rate --duration|--cycles``) or from a path file (``--path``, a
JSON list of ``{"vx", "vy", "yaw_rate", "duration_s"}``; JSON because the Pi has no YAML).
:class:`GaitSource` answers "which gait walks this command" for either gait file version:
a steering table (version 2) interpolates its grid, a forward gait file (version 1) only
walks forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, List, Optional, Sequence, Tuple, Union

from dogzilla_gait.errors import ArtifactError, ParameterError
from dogzilla_gait.policies.command_table import CommandTable
from dogzilla_gait.policies.gait import GaitParams, LegStrokes
from dogzilla_gait.policies.gait_file import GaitFile
from dogzilla_gait.policies.steer import Twist
from dogzilla_gait.reading import parse_json, read_text

PATH_KEYS: Tuple[str, ...] = ("vx", "vy", "yaw_rate", "duration_s")
MAX_SCHEDULE_S = 3600.0  # as a replay: at most an hour of gait per deploy


@dataclass(frozen=True)
class Segment:
    """One command held for a time.

    Attributes:
        twist: the body-twist command (m/s, m/s, rad/s).
        duration_s: how long it is held, s (> 0).
    """

    twist: Twist
    duration_s: float


def total_s(segments: Sequence[Segment]) -> float:
    """Gait time of the whole schedule, s."""
    return float(sum(s.duration_s for s in segments))


def command_at(segments: Sequence[Segment], t_s: float) -> Optional[Twist]:
    """The command in force at gait time ``t_s`` (None once the schedule has ended)."""
    end = 0.0
    for segment in segments:
        end += segment.duration_s
        if t_s < end - 1e-9:
            return segment.twist
    return None


def check_duration(duration_s: Any, where: str) -> float:
    """A finite, positive duration of at most :data:`MAX_SCHEDULE_S` s.

    Raises:
        ParameterError: names ``where``.
    """
    if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)):
        raise ParameterError(f"{where}: duration must be a number, got {duration_s!r}", "e.g. 2.0")
    value = float(duration_s)
    if not math.isfinite(value) or value <= 0:
        raise ParameterError(
            f"{where}: duration {value:g} s is not a positive time", "give a duration > 0 s"
        )
    if value > MAX_SCHEDULE_S:
        raise ParameterError(
            f"{where}: duration {value:g} s is more than {MAX_SCHEDULE_S:g} s",
            "deploy at most an hour at a time",
        )
    return value


def _path_segment(entry: Any, where: str) -> Segment:
    if not isinstance(entry, dict):
        raise ParameterError(f"{where}: a segment must be an object", f"give {PATH_KEYS}")
    unknown = sorted(set(entry) - set(PATH_KEYS))
    if unknown:
        raise ParameterError(
            f"{where}: unknown key {unknown[0]!r}", f"a segment has only {', '.join(PATH_KEYS)}"
        )
    if "duration_s" not in entry:
        raise ParameterError(f"{where}: missing 'duration_s'", "give every segment a duration_s")
    values = []
    for key in PATH_KEYS[:3]:
        value = entry.get(key, 0.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{where}: {key} must be a number, got {value!r}", f"fix {key}")
        if not math.isfinite(value):
            raise ParameterError(f"{where}: {key} = {value} is not finite", f"give a finite {key}")
        values.append(float(value))
    return Segment(Twist(*values), check_duration(entry["duration_s"], where))


def load_path(path: Union[str, Path]) -> List[Segment]:
    """Read a path file: a JSON list of segments (missing vx, vy, yaw_rate are 0).

    Raises:
        ArtifactError: missing or not JSON.
        ParameterError: not a list, an empty list, a NaN, a non-positive duration, an
            unknown key, or more than :data:`MAX_SCHEDULE_S` s in all; the segment named.
    """
    p = Path(path)
    text = read_text(p, "path file", ArtifactError, "check the --path file")
    # NaN and Infinity are not JSON, but Python's parser takes them: refused below.
    doc = parse_json(text, p, ArtifactError, "write the path as a JSON list of segments")
    if not isinstance(doc, list) or not doc:
        raise ParameterError(
            f"{p}: a path is a non-empty JSON list of segments",
            'e.g. [{"vx": 0.1, "vy": 0, "yaw_rate": 0, "duration_s": 2}]',
        )
    segments = [_path_segment(entry, f"{p}: segment {n}") for n, entry in enumerate(doc)]
    if total_s(segments) > MAX_SCHEDULE_S:
        raise ParameterError(
            f"{p}: the path lasts {total_s(segments):g} s, more than {MAX_SCHEDULE_S:g} s",
            "split it into several deploys",
        )
    return segments


class GaitSource:
    """The gait that walks a command, from a gait file of either version.

    Args:
        gait: a steering table (version 2) or a forward gait file (version 1).
        where: the file's name, for messages.
    """

    def __init__(self, gait: Union[CommandTable, GaitFile], where: str) -> None:
        self.gait = gait
        self.where = where
        self.is_table = isinstance(gait, CommandTable)

    @property
    def sample_period_s(self) -> float:
        """The file's sample period, s."""
        return float(self.gait.sample_period_s)

    @property
    def model_hash(self) -> Optional[str]:
        """The model the gait was tuned on."""
        return self.gait.model_hash

    @property
    def metadata(self) -> Any:
        """The file's metadata."""
        return self.gait.metadata

    def box(self) -> Tuple[Tuple[float, float], ...]:
        """(low, high) of vx, vy, wz the file can walk."""
        if isinstance(self.gait, CommandTable):
            return self.gait.box()
        return ((0.0, max(self.gait.speeds or [self.gait.params.kinematic_speed_mps])),
                (0.0, 0.0), (0.0, 0.0))  # fmt: skip

    def require(self, twist: Twist, where: str = "") -> None:
        """Refuse a command the file cannot walk (one line, the cause and the fix).

        Raises:
            ParameterError: a turn or side-step asked of a version-1 file, a backward
                command of one, or a command a table refuses.
        """
        self.gait_for(twist, where)

    def gait_for(self, twist: Twist, where: str = "") -> Tuple[GaitParams, Optional[LegStrokes]]:
        """The parameters and per-leg strokes (None: the parameters' own) for ``twist``."""
        prefix = f"{where}: " if where else ""
        if isinstance(self.gait, CommandTable):
            try:
                return self.gait.gait_for(twist)
            except ParameterError as exc:
                raise ParameterError(prefix + exc.cause, exc.fix) from None
        if not twist.is_straight:
            raise ParameterError(
                f"{prefix}a turn asked of a version-1 file: {self.where} walks forward only "
                f"(vy {twist.vy_mps:g} m/s, yaw rate {twist.wz_radps:g} rad/s asked)",
                "deploy a steering table (gait file version 2, search --config "
                "configs/steer.yaml), or ask --vx alone",
            )
        if twist.vx_mps < 0:
            raise ParameterError(
                f"{prefix}vx {twist.vx_mps:g} m/s is backwards; {self.where} walks forward only",
                "ask vx >= 0, or deploy a steering table",
            )
        return self.gait.params_for_speed(twist.vx_mps if self.gait.per_speed else None), None
