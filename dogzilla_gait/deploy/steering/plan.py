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
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.replay.plan import ReplayPlan
from dogzilla_gait.deploy.steering.cycles import (
    Changes,
    CycleGait,
    change_problems,
    describe,
    twist_key,
)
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
    """``deploy``'s choice of each cycle: the schedule's, its yaw rate corrected by heading hold.

    Args:
        cycles: from :func:`schedule_cycles`.
        changes: the checked gaits.
        wz_box: (low, high) yaw rates the table walks, rad/s.
        hold: the heading PI (None: no heading hold).
        ramp_in_s: the ramp in's length, s: its amplitude rises from 0 to 1 by a smoothstep
            (mean 1/2), so it turns half the first command's yaw rate times its length,
            which the reference heading counts.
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
        self.ramp_in_s = float(ramp_in_s)
        self.changes = changes
        self.wz_box = wz_box
        self.hold = hold
        self.n = 0  # the cycle being played
        self.yaw_deg: Optional[float] = None
        self.corrections: List[float] = [0.0]
        self.errors_deg: List[float] = []
        self._rooms: Dict[Tuple[float, float, float], Tuple[float, float]] = {}

    def first(self) -> CycleGait:
        """The gait of the ramp in and the first cycle."""
        return self.changes.gait(self.cycles[0].twist)

    def observe(self, yaw_deg: Optional[float]) -> None:
        """The IMU yaw read last, deg (None: no reply); the first one starts the hold."""
        if yaw_deg is None:
            return
        if self.hold is not None and self.hold.reference_deg is None:
            self.hold.start(yaw_deg)
            self.hold.advance(self.cycles[0].twist.wz_radps, 0.5 * self.ramp_in_s)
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
                self.changes.gait(_plus_wz(twist, dw))
            except (ParameterError, SafetyError):
                break
            last = dw
        return last

    def __call__(self, ended: CycleGait) -> Optional[CycleGait]:
        """The next cycle's gait after ``ended`` (None: the schedule is done)."""
        nominal = self.cycles[self.n].twist
        self.n += 1
        if self.hold is not None:
            self.hold.advance(nominal.wz_radps, ended.period_s)
        if self.n >= len(self.cycles):
            return None
        twist = self.cycles[self.n].twist
        if self.hold is None:
            return self.changes.gait(twist)
        fresh, self.yaw_deg = self.yaw_deg, None
        wanted = self.hold.update(fresh, ended.period_s, self.room(twist))
        correction, gait = self._safe_correction(ended, twist, wanted)
        self.hold.correction_radps = correction
        self.corrections.append(correction)
        self.errors_deg.append(self.hold.last_error_deg)
        return gait

    def candidates(self, twist: Twist, previous: float) -> List[float]:
        """The corrections the PI can move to at ``twist`` from ``previous`` in one cycle."""
        assert self.hold is not None
        g = self.hold.gains
        most = g.slew_steps * g.step_radps + 1e-9
        levels = g.levels(*self.room(twist))
        return [v for v in levels if abs(v - previous) <= most] or levels

    def _safe_correction(
        self, ended: CycleGait, twist: Twist, wanted: float
    ) -> Tuple[float, CycleGait]:
        """The correction nearest ``wanted`` whose gait the stream can change to from
        ``ended`` (a change of command and of correction together can jump further than
        either alone); :func:`precheck` made sure there is one."""
        previous = self.corrections[-1]
        options = sorted(self.candidates(twist, previous), key=lambda v: (abs(v - wanted), abs(v)))
        for value in options:
            gait = self.changes.gait(_plus_wz(twist, value))
            if not change_problems(ended, gait, self.changes.sample_period_s):
                return value, gait
        raise SafetyError(  # unreachable after precheck; stops the run if it is reached
            f"no heading correction at {describe(twist)} follows on from the last cycle",
            "deploy with --no-heading-hold",
        )


def precheck(player: ScheduleCycles) -> int:
    """Check every gait and every change the run can ask, before the port opens; how many
    changes were checked.

    Without heading hold: each cycle and each change of the schedule. With it: each
    cycle's command with every correction the PI can ask there, and from each of them at
    least one correction of the next cycle the stream can change to (the run picks the
    one nearest what the PI asks among those, :meth:`ScheduleCycles._safe_correction`).

    Raises:
        SafetyError, ParameterError: the first gait or change that fails.
    """
    checked = 0
    seen = set()
    for a, b in zip(player.cycles, player.cycles[1:]):
        key = (a.twist, b.twist)
        if key in seen:
            continue
        seen.add(key)
        for x, options in _correction_options(player, a.twist, b.twist):
            ga = player.changes.gait(x)
            problems: List[str] = []
            for y in options:
                checked += 1
                problems = change_problems(
                    ga, player.changes.gait(y), player.changes.sample_period_s
                )
                if not problems:
                    break
            if problems:
                with_hold = " with a heading correction" if player.hold is not None else ""
                raise SafetyError(
                    f"the change from {describe(x)} to {describe(y)}{with_hold} jumps further "
                    f"than the servos can follow, nothing was sent: {problems[0]}",
                    "deploy with --no-heading-hold, or a path with smaller changes",
                )
    return checked


def _correction_options(
    player: ScheduleCycles, a: Twist, b: Twist
) -> List[Tuple[Twist, List[Twist]]]:
    """Each gait the run can have at ``a``, with the gaits it can move to at ``b``."""
    if player.hold is None:
        return [(a, [b])]
    out = []
    for da in player.hold.gains.levels(*player.room(a)):
        near = player.candidates(b, da)
        out.append((_plus_wz(a, da), [_plus_wz(b, db) for db in near]))
    return out


def _plus_wz(twist: Twist, dw: float) -> Twist:
    return Twist(twist.vx_mps, twist.vy_mps, twist.wz_radps + dw)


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
    last = player.cycles[-1].twist
    if player.hold is None:
        return [player.changes.gait(last)]
    levels = player.hold.gains.levels(*player.room(last))
    return [player.changes.gait(_plus_wz(last, dw)) for dw in levels]
