"""Heading hold on a table's gaits: each next cycle's command with the PI's correction, and
the check of every change a run can ask with corrections (pure).

:class:`HeadingCorrections` is what ``deploy`` (:class:`~.plan.ScheduleCycles`) and
``drive`` (:class:`~.drive.DriveCommands`) hand the next cycle's command to: it advances
the reference heading by the command of the cycle that ended, asks the PI
(:class:`~.heading.HeadingHold`) for a correction from the IMU yaw read last, inside the
room the table leaves (:meth:`HeadingCorrections.room`), and picks the correction nearest
it whose gait the stream can change to. :func:`check_changes` checks, before the port
opens, every change between two commands a run can make, from every correction the PI can
ask at the first to at least one it can move to at the second.
"""

from __future__ import annotations

from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from dogzilla_gait.deploy.steering.cycles import (
    Changes,
    CycleGait,
    change_problems,
    describe,
    twist_key,
)
from dogzilla_gait.deploy.steering.heading import HeadingHold
from dogzilla_gait.errors import ParameterError, SafetyError
from dogzilla_gait.policies.steer import Twist


def plus_wz(twist: Twist, dw: float) -> Twist:
    """``twist`` with ``dw`` rad/s added to its yaw rate."""
    return Twist(twist.vx_mps, twist.vy_mps, twist.wz_radps + dw)


class HeadingCorrections:
    """Each next cycle's gait: its command, its yaw rate corrected by heading hold.

    Args:
        changes: the checked gaits.
        wz_box: (low, high) yaw rates the table walks, rad/s.
        hold: the heading PI (None: no heading hold; every command is played as given).
        first: the command of the ramp in and the first cycle (None: the zero command).
        ramp_in_s: the ramp in's length, s: its amplitude rises from 0 to 1 by a smoothstep
            (mean 1/2), so it turns half the first command's yaw rate times its length,
            which the reference heading counts.
    """

    def __init__(
        self,
        changes: Changes,
        wz_box: Tuple[float, float],
        hold: Optional[HeadingHold] = None,
        first: Optional[Twist] = None,
        ramp_in_s: float = 0.0,
    ) -> None:
        self.changes = changes
        self.wz_box = wz_box
        self.hold = hold
        # the command of the cycle being played, uncorrected
        self.nominal = Twist() if first is None else first
        self.ramp_in_s = float(ramp_in_s)
        self.yaw_deg: Optional[float] = None
        self.corrections: List[float] = [0.0]
        self.errors_deg: List[float] = []
        self._rooms: Dict[Tuple[float, float, float], Tuple[float, float]] = {}

    def observe(self, yaw_deg: Optional[float]) -> None:
        """The IMU yaw read last, deg (None: no reply); the first one starts the hold."""
        if yaw_deg is None:
            return
        if self.hold is not None and self.hold.reference_deg is None:
            self.hold.start(yaw_deg)
            self.hold.advance(self.nominal.wz_radps, 0.5 * self.ramp_in_s)
        self.yaw_deg = yaw_deg

    def room(self, twist: Twist) -> Tuple[float, float]:
        """The corrections the table leaves around ``twist``'s yaw rate, rad/s: inside the
        box, and out from 0 only as far as every correction level has a gait there."""
        key = twist_key(twist)
        found = self._rooms.get(key)
        if found is not None:
            return found
        box = (self.wz_box[0] - twist.wz_radps, self.wz_box[1] - twist.wz_radps)
        if self.hold is None:
            return box
        levels = self.hold.gains.levels(*box)
        up = [v for v in levels if v >= 0]
        down = [v for v in reversed(levels) if v <= 0]
        room = (self._reach(twist, down), self._reach(twist, up))
        self._rooms[key] = room
        return room

    def _reach(self, twist: Twist, levels: Sequence[float]) -> float:
        """The last of ``levels`` (from 0 outward) before one without a gait."""
        last = 0.0
        for dw in levels:
            try:
                self.changes.gait(plus_wz(twist, dw))
            except (ParameterError, SafetyError):
                break
            last = dw
        return last

    def levels(self, twist: Twist) -> List[float]:
        """Every correction the run can have at ``twist``, rad/s ([0] without heading hold)."""
        if self.hold is None:
            return [0.0]
        return self.hold.gains.levels(*self.room(twist))

    def gaits(self, twist: Twist) -> List[CycleGait]:
        """The gait of ``twist`` with every correction the run can have there."""
        return [self.changes.gait(plus_wz(twist, dw)) for dw in self.levels(twist)]

    def candidates(self, twist: Twist, previous: float) -> List[float]:
        """The corrections the PI can move to at ``twist`` from ``previous`` in one cycle."""
        if self.hold is None:
            return [0.0]
        g = self.hold.gains
        most = g.slew_steps * g.step_radps + 1e-9
        levels = self.levels(twist)
        return [v for v in levels if abs(v - previous) <= most] or levels

    def next_gait(self, ended: CycleGait, twist: Optional[Twist]) -> Optional[CycleGait]:
        """The gait of the cycle after ``ended``: ``twist`` corrected (None: the run ends).

        The reference heading first advances by the yaw rate of the command ``ended`` was
        played for, over its period.
        """
        if self.hold is not None:
            self.hold.advance(self.nominal.wz_radps, ended.period_s)
        if twist is None:
            return None
        self.nominal = twist
        if self.hold is None:
            return self.changes.gait(twist)
        fresh, self.yaw_deg = self.yaw_deg, None
        wanted = self.hold.update(fresh, ended.period_s, self.room(twist))
        correction, gait = self._safe_correction(ended, twist, wanted)
        self.hold.correction_radps = correction
        self.corrections.append(correction)
        self.errors_deg.append(self.hold.last_error_deg)
        return gait

    def _safe_correction(
        self, ended: CycleGait, twist: Twist, wanted: float
    ) -> Tuple[float, CycleGait]:
        """The correction nearest ``wanted`` whose gait the stream can change to from
        ``ended`` (a change of command and of correction together can jump further than
        either alone); :func:`check_changes` made sure there is one."""
        previous = self.corrections[-1]
        options = sorted(self.candidates(twist, previous), key=lambda v: (abs(v - wanted), abs(v)))
        for value in options:
            gait = self.changes.gait(plus_wz(twist, value))
            if not change_problems(ended, gait, self.changes.sample_period_s):
                return value, gait
        raise SafetyError(  # unreachable after check_changes; stops the run if it is reached
            f"no heading correction at {describe(twist)} follows on from the last cycle",
            "run again with --no-heading-hold",
        )


def check_changes(heading: HeadingCorrections, pairs: Iterable[Tuple[Twist, Twist]]) -> int:
    """Check every change of command in ``pairs`` with every correction; how many changes
    were checked.

    Without heading hold: each change as given. With it: from each correction the PI can
    ask at the first command, at least one correction at the second that the stream can
    change to (the run picks the one nearest what the PI asks among those,
    :meth:`HeadingCorrections.next_gait`).

    Raises:
        SafetyError, ParameterError: the first gait or change that fails.
    """
    checked = 0
    seen = set()
    for a, b in pairs:
        key = (twist_key(a), twist_key(b))
        if key in seen:
            continue
        seen.add(key)
        for da in heading.levels(a):
            x = plus_wz(a, da)
            ga = heading.changes.gait(x)
            problems: List[str] = []
            for db in heading.candidates(b, da):
                y = plus_wz(b, db)
                checked += 1
                problems = change_problems(
                    ga, heading.changes.gait(y), heading.changes.sample_period_s
                )
                if not problems:
                    break
            if problems:
                with_hold = " with a heading correction" if heading.hold is not None else ""
                raise SafetyError(
                    f"the change from {describe(x)} to {describe(y)}{with_hold} jumps further "
                    f"than the servos can follow, nothing was sent: {problems[0]}",
                    "run with --no-heading-hold, or ask smaller changes",
                )
    return checked
