"""``dogzilla-gait drive --table``: steer the robot from the keyboard with a steering table.

The commands are the table's grid nodes: each key moves the *target* one node along an
axis (:data:`~.keys.KEY_STEPS`), and at every cycle boundary the command moves one node
toward the target (with the blend cycles that change needs), so every change the run can
make is between neighbouring nodes. Before the port opens :func:`check_grid` checks every
reachable node's gait and every change between neighbouring reachable nodes, both ways
(the drive's commands are not known in advance). Heading hold corrects each cycle's yaw
rate as in ``deploy`` (:class:`~.corrections.HeadingCorrections`): the reference heading
is the commanded yaw rate integrated over time (the zero yaw rate holds the heading it
has), and the IMU yaw read each tick sets the next cycle's correction; the check before
the port opens then covers every node and every change with every correction the PI can
ask (``--no-heading-hold`` turns it off). Space sets the target to the zero
command (the robot marks time, standing); ``q`` ramps out, stops and stands; Ctrl-C stops
and stands at once. One status line (command, target, battery, heading) is redrawn in
place. Every way out of ``deploy`` holds (stop and stand on signals, link loss and
exceptions, the port lock), and the terminal is restored on each.
"""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

from dogzilla_gait.deploy.replay.on_robot import check_model_hash, deploy_on_robot, say
from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.deploy.steering.corrections import HeadingCorrections, check_changes
from dogzilla_gait.deploy.steering.cycles import MAX_BLENDS, Changes, CycleGait, describe
from dogzilla_gait.deploy.steering.heading import HeadingHold
from dogzilla_gait.deploy.steering.keys import (
    ACTIONS,
    HELP,
    KEY_STEPS,
    key_mode,
    read_keys,
    redraw,
)
from dogzilla_gait.deploy.steering.loop import (
    SteeredReport,
    SteeredRun,
    run_steered,
    steered_tick_budget,
)
from dogzilla_gait.deploy.steering.stream import SteeredStream, require_ramps
from dogzilla_gait.deploy.wire.frames import DEFAULT_STANCE_MM
from dogzilla_gait.deploy.wire.link_budget import require_fits
from dogzilla_gait.errors import ConfigError, ParameterError, SafetyError
from dogzilla_gait.policies.command_table import CommandTable, load_steering
from dogzilla_gait.policies.steer import Twist

Node = Tuple[int, int, int]
STATUS_TICKS = 5  # the status line is redrawn every this many ticks
BATTERY_EVERY = 50  # one heartbeat read in this many is of the battery


@dataclass(frozen=True)
class GridCheck:
    """What :func:`check_grid` checked.

    Attributes:
        nodes: reachable commands.
        changes: changes between neighbouring reachable nodes (each way).
        checked: changes checked with the heading corrections (0: without heading hold).
        blends: the blend cycles each change between neighbours takes, by (from, to) node:
            the fewest that keep every step safe with every correction.
    """

    nodes: int
    changes: int
    checked: int
    blends: Dict[Tuple[Node, Node], int]


def check_grid(
    table: CommandTable, changes: Changes, heading: Optional[HeadingCorrections] = None
) -> GridCheck:
    """Check every reachable node and every change between neighbouring reachable nodes,
    and with ``heading`` each of them with every heading correction the PI can ask (a
    change that corrections make too steep takes more blend cycles).

    Raises:
        ParameterError: the table has no reachable zero command.
        SafetyError: a node's gait or a change (even with blends) the servos cannot follow.
    """
    zero = zero_node(table)
    if not table.rows[zero].reachable:
        raise ParameterError(
            f"the table's zero command is marked unreachable: {table.rows[zero].reason}",
            "drive a table whose (0, 0, 0) node has a gait",
        )
    reachable = [node for node, row in sorted(table.rows.items()) if row.reachable]
    checked = 0
    for node in reachable:
        here = table.rows[node].command
        changes.gait(here)
        if heading is not None:  # a command held: its correction changes cycle to cycle
            checked += check_changes(heading, [(here, here)])
    blends = {}
    for node in reachable:
        for other in neighbours(table, node):
            a, b = table.rows[node].command, table.rows[other].command
            blends[(node, other)], n = _change_blends(a, b, changes, heading)
            checked += n
    return GridCheck(len(reachable), len(blends), checked, blends)


def _change_blends(
    a: Twist, b: Twist, changes: Changes, heading: Optional[HeadingCorrections]
) -> Tuple[int, int]:
    """The fewest blend cycles from ``a`` to ``b`` that keep every step safe with every
    heading correction, and the changes checked with them.

    Raises:
        SafetyError: even :data:`~.cycles.MAX_BLENDS` blends leave a step too steep.
    """
    least = 0
    while True:
        chain = changes.chain(a, b, least)
        if heading is None:
            return len(chain) - 1, 0
        twists = [a] + [c.twist for c in chain]
        try:
            return len(chain) - 1, check_changes(heading, zip(twists, twists[1:]))
        except SafetyError:
            if len(chain) - 1 >= MAX_BLENDS:
                raise
            least = len(chain)


def zero_node(table: CommandTable) -> Node:
    """The grid node of the zero command.

    Raises:
        ParameterError: an axis without 0.
    """
    index = []
    for name, axis in zip(("vx", "vy", "wz"), table.axes):
        hits = [i for i, v in enumerate(axis) if abs(v) < 1e-9]
        if not hits:
            raise ParameterError(
                f"the table's {name} axis {list(axis)} has no 0",
                "drive a table with 0 on every axis",
            )
        index.append(hits[0])
    return (index[0], index[1], index[2])


def neighbours(table: CommandTable, node: Node) -> List[Node]:
    """The reachable nodes one index away from ``node`` along one axis."""
    out = []
    for axis in range(3):
        for step in (-1, 1):
            other = list(node)
            other[axis] += step
            key = (other[0], other[1], other[2])
            if key in table.rows and table.rows[key].reachable:
                out.append(key)
    return out


class DriveCommands:
    """The keys' target and the command one node at a time toward it (``next_cycle``).

    Args:
        table: the steering table.
        changes: its checked gaits and changes.
        heading: each cycle's command with its heading correction (None: no heading hold).
        blends: the blend cycles of each change between neighbours (:class:`GridCheck`;
            missing: the fewest :meth:`~.cycles.Changes.chain` finds).
    """

    def __init__(
        self,
        table: CommandTable,
        changes: Changes,
        heading: Optional[HeadingCorrections] = None,
        blends: Optional[Dict[Tuple[Node, Node], int]] = None,
    ) -> None:
        self.table = table
        self.changes = changes
        self.blends = {} if blends is None else blends
        self.node = self.target = zero_node(table)
        self.heading = HeadingCorrections(changes, table.box()[2]) if heading is None else heading
        self.queue: List[Twist] = []
        self.quit = False
        self.note = ""

    def twist(self, node: Node) -> Twist:
        """The command of a node."""
        return self.table.rows[node].command

    def first(self) -> CycleGait:
        """The zero command's gait: the ramp in and the first cycle."""
        return self.changes.gait(self.twist(self.node))

    def press(self, key: str) -> Optional[str]:
        """Apply one key; the action it asks ("quit", "interrupt") or None."""
        action = ACTIONS.get(key)
        if action == "stop":
            self.target = zero_node(self.table)
            return None
        if action is not None:
            return action
        axis, step = KEY_STEPS[key]
        other = list(self.target)
        other[axis] += step
        key_node = (other[0], other[1], other[2])
        row = self.table.rows.get(key_node)
        if row is None or not row.reachable:
            self.note = "edge of the table"
            return None
        self.note = ""
        self.target = key_node
        return None

    def __call__(self, ended: CycleGait) -> Optional[CycleGait]:
        """The next cycle's gait, heading-corrected: a blend under way, one node toward the
        target, or None after ``q``."""
        return self.heading.next_gait(ended, self._next_command())

    def _next_command(self) -> Optional[Twist]:
        """The next cycle's command, uncorrected (None: ramp out)."""
        if self.queue:
            return self.queue.pop(0)
        if self.quit:
            return None
        step = self._step()
        if step is None:
            return self.twist(self.node)
        least = self.blends.get((self.node, step), 0)
        chain = self.changes.chain(self.twist(self.node), self.twist(step), least)
        self.node = step
        self.queue = [c.twist for c in chain[1:]]
        return chain[0].twist

    def _step(self) -> Optional[Node]:
        """The neighbour of the current node nearest the target (None: there already)."""
        if self.node == self.target:
            return None
        best = None
        for other in neighbours(self.table, self.node):
            gap = sum(abs(a - b) for a, b in zip(other, self.target))
            if best is None or gap < best[0]:
                best = (gap, other)
        here = sum(abs(a - b) for a, b in zip(self.node, self.target))
        return best[1] if best is not None and best[0] < here else None


def status_line(commands: DriveCommands, report: SteeredReport) -> str:
    """The status line: the command (and the target it moves to), battery, heading."""
    now, target = commands.twist(commands.node), commands.twist(commands.target)
    battery = "?" if report.battery_pct is None else f"{report.battery_pct}"
    heading = f"{report.yaw_deg[-1]:+.1f}" if report.yaw_deg else "?"
    aim = "" if commands.target == commands.node else f" -> {describe(target)}"
    note = f"  [{commands.note}]" if commands.note else ""
    return f"command {describe(now)}{aim}  battery {battery} %  heading {heading} deg{note}"


def drive(request: DeployRequest, key_fd: int) -> int:
    """Keyboard teleop of ``request.gait`` on ``request.port``, keys read from ``key_fd``.

    Returns:
        0 after ``q``, ``128 + N`` after a signal or Ctrl-C (stop and stand sent).

    Raises:
        DogzillaError: a table, grid or link that is refused (before any byte when it
            can be known then).
    """
    from dogzilla_gait.policies.calibration import load_calibration

    calibration = load_calibration(request.calibration) if request.calibration else None
    table = load_steering(request.gait)
    if not isinstance(table, CommandTable):
        raise ConfigError(
            f"{request.gait} is a forward gait (version 1); drive steers a steering table",
            "drive a version-2 table (search --config configs/steer.yaml), or deploy --vx",
        )
    if not os.isatty(key_fd):
        raise ConfigError(
            "drive reads keys from a terminal; stdin is not one", "run it in a terminal"
        )
    period = table.sample_period_s if request.period_s is None else float(request.period_s)
    changes = Changes(table.gait_for, period, calibration)
    hold_on = bool(request.heading_hold)
    grid = check_grid(table, changes, _corrections(table, changes, hold_on))
    check_model_hash(
        table.model_hash,
        request.allow_model_mismatch,
        calibration,
        table.metadata.get("calibration"),
    )
    n_ramp = int(round(request.ramp_s / period))
    make_plan = _plan_maker(table, changes, period, n_ramp, key_fd, calibration, hold_on, grid)
    first = make_plan()  # the ramps and the tick budget checked from the default stance
    budget = steered_tick_budget(_first_frames(first), period)
    print(
        f"table {request.gait}: {grid.nodes} reachable commands and {grid.changes} changes between"
        " neighbours checked; every gait and change within the limits"
    )
    if hold_on:
        print(
            f"heading hold on: {grid.checked} changes checked with every correction the PI can ask"
            " (--no-heading-hold to turn it off)"
        )
    else:
        print("heading hold off")
    say(budget.summary() + "; the heartbeat reads the IMU yaw (and the battery)")
    require_fits(budget)
    say(HELP)
    with key_mode(key_fd):
        return deploy_on_robot(request, make_plan, calibration, run=_run)


def _first_frames(run: SteeredRun) -> List[bytes]:
    """A sample's frames (every LEG_POS frame has the same length)."""
    import numpy as np

    from dogzilla_gait.deploy.wire.frames import leg_position_frames

    return leg_position_frames(np.broadcast_to(run.stream.stance, (4, 3)))


def _corrections(
    table: CommandTable, changes: Changes, hold_on: bool, ramp_in_s: float = 0.0
) -> HeadingCorrections:
    """A run's heading corrections: a fresh PI (``hold_on``) inside the table's yaw rates."""
    hold = HeadingHold() if hold_on else None
    return HeadingCorrections(changes, table.box()[2], hold, Twist(), ramp_in_s)


def _plan_maker(
    table: CommandTable,
    changes: Changes,
    period: float,
    n_ramp: int,
    key_fd: int,
    calibration: Any,
    hold_on: bool,
    grid: GridCheck,
) -> Any:
    """The plan from a stance: a fresh key state and heading PI, the stream, the status
    line per tick."""

    def make_plan(stance_mm: Any = DEFAULT_STANCE_MM) -> SteeredRun:
        heading = _corrections(table, changes, hold_on, n_ramp * period)
        commands = DriveCommands(table, changes, heading, grid.blends)
        _check_ramps(commands, period, n_ramp, stance_mm, calibration)
        stream = SteeredStream(commands.first(), commands, period, n_ramp, stance_mm)

        def on_tick(k: int, report: SteeredReport) -> None:
            for key in read_keys(key_fd):
                action = commands.press(key)
                if action == "quit":
                    commands.quit = True
                elif action == "interrupt":
                    os.kill(os.getpid(), signal.SIGINT)  # the driver's way out: stop, stand
            if k % STATUS_TICKS == 0:
                redraw(status_line(commands, report))

        def notes(report: SteeredReport) -> None:
            say("")  # the status line ends
            if hold_on:
                report.corrections_radps = list(heading.corrections)
                report.errors_deg = list(heading.errors_deg)

        return SteeredRun(
            stream, heading.observe, calibration, on_tick=on_tick,
            battery_every=BATTERY_EVERY, notes=notes,
        )  # fmt: skip

    return make_plan


def _check_ramps(
    commands: DriveCommands, period: float, n_ramp: int, stance_mm: Any, calibration: Any
) -> None:
    """The ramp in to the zero command and out of every reachable node (with every heading
    correction there), from the stance."""
    rows = sorted(commands.table.rows.items())
    gaits = [g for _, row in rows if row.reachable for g in commands.heading.gaits(row.command)]
    require_ramps(gaits, period, n_ramp, stance_mm, calibration)


def _run(dog: Any, plan: SteeredRun, link_timeout_s: Optional[float] = None) -> Any:
    return run_steered(dog, plan, link_timeout_s=link_timeout_s)
