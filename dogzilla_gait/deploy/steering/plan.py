"""``deploy``'s cycles: the schedule as whole cycles, heading hold's corrections, and the
check of every gait and change a run can ask for (pure).

:func:`schedule_cycles` plays each segment as whole cycles of its gait (its command scaled
so the cycles travel and turn what the segment asks; blend cycles between segments where
a direct change is too steep). :class:`ScheduleCycles` is the stream's ``next_cycle``:
each cycle's yaw rate corrected by heading hold from the IMU yaw read last.
:func:`precheck` checks, before the port opens, every gait and every change such a run
can ask for; :func:`nominal_plan` is the run without corrections as a replay plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.replay.plan import ReplayPlan
from dogzilla_gait.deploy.steering.corrections import HeadingCorrections, check_changes
from dogzilla_gait.deploy.steering.cycles import Changes, CycleGait
from dogzilla_gait.deploy.steering.heading import HeadingHold
from dogzilla_gait.deploy.steering.schedule import Segment
from dogzilla_gait.deploy.steering.stream import SteeredStream
from dogzilla_gait.errors import ParameterError, SafetyError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.steer import Twist


@dataclass(frozen=True)
class CycleCommand:
    """One cycle of the schedule: its command and the segment it belongs to (-1: a blend).

    A blend between the cycles of segments ``between`` is ``weight`` of the way from the
    first's command to the second's.
    """

    twist: Twist
    segment: int
    between: Tuple[int, int] = (0, 0)
    weight: float = 0.0


REST = -2  # the segment index of the cycles of the zero command around a schedule


def schedule_cycles(
    segments: Sequence[Segment],
    changes: Changes,
    exact: bool = True,
    rest: Optional[Twist] = None,
) -> List[CycleCommand]:
    """The schedule as whole cycles: each segment ``round(duration / period)`` cycles of its
    gait (at least one), blend cycles between segments where a direct change is too steep.

    With ``exact`` (a steering table) each segment's command is scaled so that its whole
    cycles travel and turn what the segment asks (:func:`exact_command`): a path's turns
    end on their intended headings. With ``rest`` (the zero command) the schedule begins
    and ends with one cycle of it, so the ramps in and out mark time and add no motion.

    Raises:
        ParameterError, SafetyError: a segment that cannot be walked, or a change that
            even blends cannot make (before the port opens).
    """
    planned = [
        exact_command(segment, changes) if exact else _rounded(segment, changes)
        for segment in segments
    ]
    out = _cycles(planned, changes, rest)
    if not exact:
        return out
    # Blends between segments move and turn too: each pass rescales every segment for the
    # blends of the last schedule. A rescaled command could need fewer blends and the next
    # pass more again, so a transition keeps at least the blends it had: the counts only
    # grow (to MAX_BLENDS at most) and the passes settle.
    for _ in range(BLEND_PASSES):
        planned = [
            (_share_blends(out, i, segment, changes, twist), n)
            for i, (segment, (twist, n)) in enumerate(zip(segments, planned))
        ]
        out = _cycles(planned, changes, rest, _blend_counts(out))
    return out


def _blend_counts(cycles: Sequence[CycleCommand]) -> List[int]:
    """The number of blend cycles at each change of segment, in order."""
    counts: List[int] = []
    run = 0
    for previous, cycle in zip(cycles, cycles[1:]):
        if cycle.segment == -1:
            run += 1
        elif cycle.segment != previous.segment or run:
            counts.append(run)
            run = 0
    return counts


# Passes of :func:`_share_blends`: each takes the blends of the last schedule into account.
BLEND_PASSES = 6


def _walked(cycles: Sequence[CycleCommand], i: int, twist: Twist, changes: Changes) -> np.ndarray:
    """What segment ``i`` travels and turns at ``twist``: its cycles and its blend shares."""
    walked = np.zeros(3)
    for c in cycles:
        period = changes.gait(c.twist).period_s
        if c.segment == i:
            walked += twist.as_array() * period
        elif c.segment == -1 and i in c.between:
            share = c.weight if c.between[1] == i else 1.0 - c.weight
            walked += share * twist.as_array() * period
    return walked


def _cycles(
    planned: Sequence[Tuple[Twist, int]],
    changes: Changes,
    rest: Optional[Twist],
    min_blends: Sequence[int] = (),
) -> List[CycleCommand]:
    """The cycles of each segment's (command, count), blends between (at least
    ``min_blends[k]`` at the k-th change), rest around."""
    out: List[CycleCommand] = [] if rest is None else [CycleCommand(rest, REST)]
    wanted = list(min_blends)
    changes_made = 0

    def add(cycle: CycleCommand, n: int) -> None:
        nonlocal changes_made
        least = wanted[changes_made] if changes_made < len(wanted) else 0
        changes_made += int(bool(out))
        _append(out, cycle, n, changes, least)

    for i, (twist, n) in enumerate(planned):
        add(CycleCommand(twist, i), n)
    if rest is not None:
        add(CycleCommand(rest, REST), 1)
    return out


def _share_blends(
    cycles: Sequence[CycleCommand], i: int, segment: Segment, changes: Changes, twist: Twist
) -> Twist:
    """Segment ``i``'s command rescaled so that its cycles and its share of the blends
    beside it (a blend ``w`` of the way from A to B: 1 - w of it is A's, w is B's) travel
    and turn what the segment asks, axis by axis."""
    walked = _walked(cycles, i, twist, changes)
    asked = segment.twist.as_array() * segment.duration_s
    scale = np.divide(asked, walked, out=np.ones(3), where=np.abs(walked) > 1e-12)
    return Twist.from_sequence(twist.as_array() * scale)


def _append(
    out: List[CycleCommand], cycle: CycleCommand, n: int, changes: Changes, min_blends: int = 0
) -> None:
    """``n`` cycles of ``cycle``, after the blends a change from the last one needs."""
    if out:
        blends = changes.chain(out[-1].twist, cycle.twist, min_blends)[:-1]
        pair = (out[-1].segment, cycle.segment)
        for k, blend in enumerate(blends):
            weight = (k + 1) / (len(blends) + 1)
            out.append(CycleCommand(blend.twist, -1, pair, weight))
    out.extend(cycle for _ in range(n))


def _rounded(segment: Segment, changes: Changes) -> Tuple[Twist, int]:
    period = changes.gait(segment.twist).period_s
    return segment.twist, max(1, int(round(segment.duration_s / period)))


def exact_command(segment: Segment, changes: Changes) -> Tuple[Twist, int]:
    """The segment's command scaled by ``duration / (n T)`` and its whole cycles ``n``:
    ``n`` cycles of period ``T`` at the scaled command travel and turn what ``duration``
    at the command asks. ``n`` is the nearest whole number of cycles, or the one above
    when the scaled command leaves what the table walks."""
    twist, n = _rounded(segment, changes)
    for cycles in (n, n + 1):
        try:
            return _scaled(segment, changes, cycles), cycles
        except (ParameterError, SafetyError):
            continue
    return twist, n  # the command itself then (its own refusal comes from the caller)


def _scaled(segment: Segment, changes: Changes, cycles: int) -> Twist:
    """Scale until the period at the scaled command gives back the duration (periods are
    interpolated between nodes, so the scale moves the period a little)."""
    base = segment.twist.as_array()
    twist = segment.twist
    for _ in range(3):
        period = changes.gait(twist).period_s
        twist = Twist.from_sequence(base * (segment.duration_s / (cycles * period)))
    changes.gait(twist)
    return twist


class ScheduleCycles:
    """``deploy``'s choice of each cycle: the schedule's, its yaw rate corrected by heading
    hold (:class:`~.corrections.HeadingCorrections`).

    Args:
        cycles: from :func:`schedule_cycles`.
        changes: the checked gaits.
        wz_box: (low, high) yaw rates the table walks, rad/s.
        hold: the heading PI (None: no heading hold).
        ramp_in_s: the ramp in's length, s (the reference heading counts its turn).
    """

    def __init__(
        self,
        cycles: Sequence[CycleCommand],
        changes: Changes,
        wz_box: Tuple[float, float],
        hold: Optional[HeadingHold] = None,
        ramp_in_s: float = 0.0,
    ) -> None:
        self.cycles = list(cycles)
        self.changes = changes
        self.wz_box = wz_box
        self.hold = hold
        self.heading = HeadingCorrections(changes, wz_box, hold, self.cycles[0].twist, ramp_in_s)
        self.n = 0  # the cycle being played
        self.observe = self.heading.observe
        self.room = self.heading.room
        self.candidates = self.heading.candidates

    @property
    def corrections(self) -> List[float]:
        """The heading correction of every cycle so far, rad/s."""
        return self.heading.corrections

    @property
    def errors_deg(self) -> List[float]:
        """The heading error at every cycle boundary so far, deg."""
        return self.heading.errors_deg

    def first(self) -> CycleGait:
        """The gait of the ramp in and the first cycle."""
        return self.changes.gait(self.cycles[0].twist)

    def __call__(self, ended: CycleGait) -> Optional[CycleGait]:
        """The next cycle's gait after ``ended`` (None: the schedule is done)."""
        self.n += 1
        twist = self.cycles[self.n].twist if self.n < len(self.cycles) else None
        return self.heading.next_gait(ended, twist)


def precheck(player: ScheduleCycles) -> int:
    """Check every gait and every change the run can ask, before the port opens; how many
    changes were checked (:func:`~.corrections.check_changes` of each cycle and the next).

    Raises:
        SafetyError, ParameterError: the first gait or change that fails.
    """
    twists = [c.twist for c in player.cycles]
    return check_changes(player.heading, zip(twists, twists[1:]))


def nominal_plan(
    player: ScheduleCycles,
    sample_period_s: float,
    n_ramp: int,
    stance_mm: Sequence[float],
    calibration: Optional[Calibration] = None,
) -> ReplayPlan:
    """The run without heading corrections as a replay plan (dry run, ``--no-heading-hold``,
    and the ramps' check against the stance)."""
    plain = ScheduleCycles(player.cycles, player.changes, player.wz_box, None)
    stream = SteeredStream(plain.first(), plain, sample_period_s, n_ramp, stance_mm)
    feet, phase = stream.drain()
    first = plain.first()
    return ReplayPlan(
        first.params, float(sample_period_s), feet, phase, "feet", None, None, calibration
    )


def last_gaits(player: ScheduleCycles) -> List[CycleGait]:
    """Every gait the run's last cycle can have: its command with each correction there."""
    return player.heading.gaits(player.cycles[-1].twist)
