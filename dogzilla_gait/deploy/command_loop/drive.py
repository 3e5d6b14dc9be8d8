"""``dogzilla-gait drive --policy POLICY.npz``: the command policy, its command set from the keys.

The keys of the table's ``drive`` (:data:`~dogzilla_gait.deploy.steering.keys.KEY_STEPS`)
move one axis of the command one level (:func:`command_levels`: multiples of
:data:`LEVEL_STEPS`, the searched steering grid's spacing, and the ends of the policy's
command box), and the policy decides every half cycle on the command set then
(:func:`~.loop.run_command_loop`); its gait is safe by construction
(:mod:`~dogzilla_gait.policies.command_gait` scales every change into what the servos
follow across the boundary), so a key may change the
command at any half cycle. Space sets the zero command (marking time), ``q`` ends the
commands (the ramp out, stop and stand), Ctrl-C stops and stands at once; a signal, link
loss or a step the servos cannot follow stops and stands as in ``deploy --policy``.

Before the port opens: the policy file (a command policy, its model, a box holding the zero
command), the request (the policy's own period), the ramp in to the
zero command and the ramp out of every command the keys can set (their nominal gaits), and
the link budget of a tick (a sample and the three IMU reads).
"""

from __future__ import annotations

import math
import os
import signal
from typing import Any, List, Optional, Sequence, Tuple

from dogzilla_gait.deploy.closed_loop.plan import budget_lines, require_observable
from dogzilla_gait.deploy.command_loop.deploy import check_model, latency_of, refuse_unrunnable
from dogzilla_gait.deploy.command_loop.loop import CommandReport, run_command_loop
from dogzilla_gait.deploy.command_loop.plan import (
    IMU_READS,
    CommandPlan,
    command_box,
    command_tick_budget,
    gait_ticks,
    ramp_samples,
    require_ramps,
)
from dogzilla_gait.deploy.replay.on_robot import deploy_on_robot, say
from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.deploy.steering.cycles import describe
from dogzilla_gait.deploy.steering.keys import (
    ACTIONS,
    HELP,
    KEY_STEPS,
    key_mode,
    read_keys,
    redraw,
)
from dogzilla_gait.deploy.wire import protocol
from dogzilla_gait.deploy.wire.frames import DEFAULT_STANCE_MM
from dogzilla_gait.errors import ArtifactError, ConfigError
from dogzilla_gait.policies.steer import Twist

# One key's step per axis (vx m/s, vy m/s, wz rad/s): configs/steer.yaml's grid spacing, so
# a key asks of the policy what it asks of the searched table.
LEVEL_STEPS = (0.1, 0.1, 0.75)
RAMP_OUT_ENDS = (gait_ticks(2), gait_ticks(3))  # the ramp out after an even and an odd half
STATUS_TICKS = 5  # the status line is redrawn every this many ticks
Box = Sequence[Tuple[float, float]]


def command_levels(low: float, high: float, step: float) -> List[float]:
    """The values one axis' keys step through: the multiples of ``step`` inside
    ``[low, high]`` and the two ends, ascending."""
    first, last = math.ceil(low / step - 1e-9), math.floor(high / step + 1e-9)
    inside = [round(n * step, 9) for n in range(first, last + 1)]
    return sorted({float(low), float(high), *(v for v in inside if low < v < high)})


class KeyCommands:
    """The command the keys set, inside the policy's command box (a command source of
    :class:`~.plan.CommandPlan`: asked as each half cycle is decided).

    Args:
        box: the policy's command box, (low, high) of vx, vy (m/s) and wz (rad/s).
    """

    def __init__(self, box: Box) -> None:
        self.levels = [command_levels(lo, hi, s) for (lo, hi), s in zip(box, LEVEL_STEPS)]
        self.values = [0.0, 0.0, 0.0]
        self.quit = False
        self.note = ""

    @property
    def n_halves(self) -> Optional[int]:
        """Not known in advance: the run ends after ``q``."""
        return None

    @property
    def twist(self) -> Twist:
        """The command the keys set."""
        return Twist(*self.values)

    def command(self, half: int) -> Optional[Twist]:
        """The command for half cycle ``half``: the keys' (None after ``q``: ramp out)."""
        return None if self.quit else self.twist

    def press(self, key: str) -> Optional[str]:
        """Apply one key; the action it asks ("quit", "interrupt") or None."""
        action = ACTIONS.get(key)
        if action == "stop":
            self.values, self.note = [0.0, 0.0, 0.0], ""
            return None
        if action is not None:
            self.quit = self.quit or action == "quit"
            return action
        axis, step = KEY_STEPS[key]
        levels, now = self.levels[axis], self.values[axis]
        ahead = [v for v in levels if (v - now) * step > 1e-9]
        if not ahead:
            self.note = "edge of the command box"
            return None
        self.note = ""
        self.values[axis] = min(ahead) if step > 0 else max(ahead)
        return None

    def reachable(self) -> List[Twist]:
        """Every command the keys can set."""
        vx, vy, wz = self.levels
        return [Twist(a, b, c) for a in vx for b in vy for c in wz]


def status_line(commands: KeyCommands, report: CommandReport) -> str:
    """The status line: the command, the half cycles decided, the heading."""
    heading = f"{report.yaw_deg[-1]:+.1f}" if report.yaw_deg else "?"
    note = f"  [{commands.note}]" if commands.note else ""
    return (
        f"command {describe(commands.twist)}  half cycles {report.decisions}  heading "
        f"{heading} deg{note}"
    )


def _require_zero_inside(box: Box, policy_path: str) -> None:
    """The keys start at the zero command: refuse a box that does not hold it."""
    names = ("vx", "vy", "yaw rate")
    for name, (lo, hi) in zip(names, box):
        if not lo <= 0.0 <= hi:
            raise ArtifactError(
                f"{policy_path}: the policy's {name} box [{lo:g}, {hi:g}] does not hold 0; "
                "drive starts from the zero command",
                "drive a command policy trained on a box around (0, 0, 0)",
            )


def drive_policy(request: DeployRequest, key_fd: int) -> int:
    """Keyboard teleop of the command policy ``request.policy`` on ``request.port``, keys
    read from ``key_fd`` (module doc).

    Returns:
        0 after ``q``, ``128 + N`` after a signal or Ctrl-C (stop and stand sent).

    Raises:
        DogzillaError: a policy, request, terminal or link that is refused (before any
            byte when it can be known then).
    """
    from dogzilla_gait.policies.actor import load_policy
    from dogzilla_gait.policies.calibration import load_calibration

    if not request.policy:
        raise ConfigError("no policy file given", "pass --policy POLICY.npz")
    policy = load_policy(request.policy)
    box = command_box(policy)
    _require_zero_inside(box, request.policy)
    refuse_unrunnable(request)
    if not os.isatty(key_fd):
        raise ConfigError(
            "drive reads keys from a terminal; stdin is not one", "run it in a terminal"
        )
    calibration = load_calibration(request.calibration) if request.calibration else None
    check_model(policy, calibration, request.allow_model_mismatch)
    n_ramp = ramp_samples(request.ramp_s)
    latency = latency_of(calibration)
    make_plan = _plan_maker(
        policy, box, n_ramp, latency, calibration, key_fd, request.heading_hold
    )  # fmt: skip
    plan = make_plan()  # the ramps checked from the default stance
    budget = command_tick_budget(plan, request.write_mode, request.per_byte, protocol.BAUDRATE)
    print(
        f"policy {request.policy}: {len(KeyCommands(box).reachable())} commands the keys can "
        f"set in the box {_box_text(box)}; the ramp out of each checked; one decision every "
        "half cycle"
    )
    for line in budget_lines(budget, IMU_READS):
        say(line)
    require_observable(budget, IMU_READS)
    say(HELP)
    with key_mode(key_fd):
        return deploy_on_robot(request, make_plan, calibration, run=_run)


def _box_text(box: Box) -> str:
    lo, hi = zip(*box)
    return f"vx [{lo[0]:g}, {hi[0]:g}] m/s, vy [{lo[1]:g}, {hi[1]:g}] m/s, yaw rate " + (
        f"[{lo[2]:g}, {hi[2]:g}] rad/s"
    )


def _plan_maker(
    policy: Any,
    box: Box,
    n_ramp: int,
    latency_s: float,
    calibration: Any,
    key_fd: int,
    heading_hold: bool = True,
) -> Any:
    """The plan from a stance: the ramp in to the zero command and the ramp out of every
    command the keys can set checked from there (nominal gaits), fresh keys (the zero
    command), the keys read and the status line redrawn after every tick."""
    import numpy as np

    def make_plan(stance_mm: Any = DEFAULT_STANCE_MM) -> CommandPlan:
        keys = KeyCommands(box)

        def on_tick(k: int, report: CommandReport) -> None:
            for key in read_keys(key_fd):
                if keys.press(key) == "interrupt":
                    os.kill(os.getpid(), signal.SIGINT)  # the driver's way out: stop, stand
            if k % STATUS_TICKS == 0:
                redraw(status_line(keys, report))

        stance = np.broadcast_to(np.asarray(stance_mm, dtype=float), (4, 3)).copy()
        outs = [(twist, end) for twist in keys.reachable() for end in RAMP_OUT_ENDS]
        require_ramps(Twist(), outs, n_ramp, stance, calibration)
        return CommandPlan(
            policy, keys, n_ramp, stance, latency_s, calibration, on_tick,
            heading_hold=heading_hold,
        )  # fmt: skip

    return make_plan


def _run(dog: Any, plan: CommandPlan, link_timeout_s: Optional[float] = None) -> Any:
    """The run, its status line ended on every way out."""
    try:
        return run_command_loop(dog, plan, link_timeout_s=link_timeout_s)
    finally:
        say("")
