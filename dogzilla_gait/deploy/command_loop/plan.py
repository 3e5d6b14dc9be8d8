"""The command policy's deploy, its pure parts: the policy checked, the schedule of half
cycles, one decision, the ramps and the link budget of a tick.

:mod:`dogzilla_gait.deploy.command_loop.loop` runs them on the robot (its docstring says
how a half cycle is timed); here everything is arithmetic on the policy file, the
commands and the readings, so a test reaches it without a port. The gait of every half
cycle is :func:`~dogzilla_gait.policies.command_gait.half_cycle_gait`'s and the
observation :func:`~dogzilla_gait.policies.command_obs.command_observation`'s: the
functions ``DogzillaCommand-v0`` steps with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Protocol, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.closed_loop.plan import SensorRead, tick_link_budget
from dogzilla_gait.deploy.replay.plan import PHASE_GAIT, ReplayPlan, require_safe
from dogzilla_gait.deploy.steering.heading import HeadingHold
from dogzilla_gait.deploy.steering.schedule import Segment
from dogzilla_gait.deploy.wire import bytemaps, registers
from dogzilla_gait.deploy.wire.frames import (
    continuity_violations,
    leg_position_frames,
    sent_targets,
)
from dogzilla_gait.deploy.wire.link_budget import LinkBudget
from dogzilla_gait.errors import ArtifactError, ParameterError, SafetyError
from dogzilla_gait.policies import command_gait, command_obs
from dogzilla_gait.policies.actor_net import ActorPolicy
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.steer import Twist

ENV_ID = "DogzillaCommand-v0"  # deploy knows no env: the id the env exports with
ACTS_EVERY_HALF_CYCLE = "half_cycle"
PERIOD_S = command_gait.SAMPLE_PERIOD_S
BOX_TOL = 1e-9
MAX_HALVES = int(3600.0 / command_gait.HALF_S)  # an hour, as a replay
_REEXPORT = "export a DogzillaCommand-v0 run: dogzilla-gait export RUN_DIR --policy FILE.npz"

# Every tick reads the IMU: the decision takes the last tick's reading of a half cycle,
# and the reads are the link's heartbeat on the other ticks.
IMU_READS: Tuple[SensorRead, ...] = (
    SensorRead("IMU_ROLL", registers.IMU_ROLL, registers.FLOAT_LEN),
    SensorRead("IMU_PITCH", registers.IMU_PITCH, registers.FLOAT_LEN),
    SensorRead("IMU_YAW", registers.IMU_YAW, registers.FLOAT_LEN),
)


# ---------------------------------------------------------------------------------------
# the policy file
# ---------------------------------------------------------------------------------------
def is_command_policy(policy: ActorPolicy) -> bool:
    """Whether ``policy`` acts every half cycle (a command policy, not a residual one)."""
    return policy.metadata.get("acts_every") == ACTS_EVERY_HALF_CYCLE


def _refuse(cause: str, fix: str = _REEXPORT) -> ArtifactError:
    return ArtifactError(cause, fix)


def command_box(policy: ActorPolicy) -> Tuple[Tuple[float, float], ...]:
    """Check that the driver can run ``policy`` every half cycle; its command box.

    The policy must be ``DogzillaCommand-v0``'s: acting every half cycle at the gait's
    sample period, on :func:`~dogzilla_gait.policies.command_gait.action_layout`'s action
    and :func:`~dogzilla_gait.policies.command_obs.observation_layout`'s observation (entry
    by entry with its scale), the fixed-timing trot, and a finite command box.

    Raises:
        ArtifactError: a policy of another kind, layout or box (one line: cause and fix).
    """
    meta = policy.metadata
    if meta.get("acts_every") != ACTS_EVERY_HALF_CYCLE or meta.get("env_id") != ENV_ID:
        raise _refuse(
            f"the policy ({meta.get('env_id')}) acts every {meta.get('acts_every')}, not every "
            f"half cycle: it is no command policy ({ENV_ID})",
            "deploy a residual policy with its gait file (deploy GAIT.json --policy F --vx V), "
            "or " + _REEXPORT,
        )
    if not math.isclose(policy.control_period_s, PERIOD_S, abs_tol=1e-12):
        raise _refuse(
            f"the policy's control period is {policy.control_period_s:g} s; the command gait's "
            f"step height caps hold for {PERIOD_S:g} s samples"
        )
    declared = [(f["name"], float(f["low"]), float(f["high"])) for f in meta["action"]["fields"]]
    expected = command_gait.action_layout()
    same = len(declared) == len(expected) and all(
        a[0] == b[0] and math.isclose(a[1], b[1]) and math.isclose(a[2], b[2])
        for a, b in zip(declared, expected)
    )
    if not same:
        raise _refuse(
            f"the policy's action ({', '.join(d[0] for d in declared)}) is not the command "
            f"gait's ({', '.join(command_gait.ACTION_NAMES)})"
        )
    observed = [(f["name"], float(f["scale"])) for f in meta["observation"]["fields"]]
    readable = [(n, s) for n, _, s in command_obs.observation_layout(command_gait.ACTION_NAMES)]
    if observed != readable:
        raise _refuse(
            f"the policy observes {', '.join(n for n, _ in observed)}; the driver builds "
            f"{', '.join(n for n, _ in readable)}"
        )
    _check_base_gait(meta.get("base_params"))
    return _box(meta.get("command_box"))


def _check_base_gait(base: Any) -> None:
    """The policy's base gait must be the command gait's timing (the action sets no more)."""
    nominal = command_gait.base_gait().to_dict()
    keys = ("period_s", "beta", "zn_mm", "shape", "phase_order")
    if not isinstance(base, dict) or any(base.get(k) != nominal.get(k) for k in keys):
        raise _refuse(
            "the policy's base_params are not the command gait's timing (period "
            f"{command_gait.PERIOD_S:g} s, duty {command_gait.BETA:g}, stance "
            f"{command_gait.ZN_MM:g} mm)"
        )


def _box(doc: Any) -> Tuple[Tuple[float, float], ...]:
    ok = isinstance(doc, list) and len(doc) == 3
    pairs: List[Tuple[float, float]] = []
    for pair in doc if ok else []:
        if not (isinstance(pair, list) and len(pair) == 2):
            ok = False
            break
        lo, hi = pair
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (lo, hi)) or lo > hi:
            ok = False
            break
        pairs.append((float(lo), float(hi)))
    if not ok:
        raise _refuse(f"the policy's command_box {doc!r} is not three finite (low, high) pairs")
    return tuple(pairs)


def require_in_box(segments: Sequence[Segment], box: Sequence[Tuple[float, float]], where: str):
    """Refuse a command outside the policy's command box (the segment and the bound named).

    Raises:
        ParameterError: one line: segment, command, box.
    """
    names = ("vx", "vy", "yaw rate")
    units = ("m/s", "m/s", "rad/s")
    for n, segment in enumerate(segments):
        values = (segment.twist.vx_mps, segment.twist.vy_mps, segment.twist.wz_radps)
        for name, unit, value, (lo, hi) in zip(names, units, values, box):
            if not lo - BOX_TOL <= value <= hi + BOX_TOL:
                place = f"{where}: segment {n}" if len(segments) > 1 or where != "the command" \
                    else where  # fmt: skip
                raise ParameterError(
                    f"{place}: {name} {value:g} {unit} is outside the policy's command box "
                    f"[{lo:g}, {hi:g}] {unit}",
                    f"ask a {name} in [{lo:g}, {hi:g}] {unit}, or train the policy on a wider box",
                )


# ---------------------------------------------------------------------------------------
# the schedule: half cycles, each with its command
# ---------------------------------------------------------------------------------------
def half_commands(segments: Sequence[Segment]) -> List[Twist]:
    """The command of every half cycle: each segment is ``round(duration / (T/2))`` half
    cycles (at least one); a command changes only at a half-cycle boundary.

    Raises:
        ParameterError: more than an hour in all.
    """
    halves: List[Twist] = []
    for segment in segments:
        n = max(1, int(round(segment.duration_s / command_gait.HALF_S)))
        halves.extend([segment.twist] * n)
    if len(halves) > MAX_HALVES:
        raise ParameterError(
            f"the schedule is {len(halves)} half cycles, more than an hour", "deploy less at once"
        )
    return halves


def gait_ticks(n_halves: int) -> int:
    """Samples of ``n_halves`` half cycles (8 and 7 in turn at 20 ms)."""
    return int(command_gait.half_cycle_ticks(n_halves - 1, PERIOD_S)[-1]) + 1


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def gait_feet(gait: command_gait.HalfGait, ticks: np.ndarray) -> np.ndarray:
    """The feet of ``gait`` at gait ticks ``ticks`` (negative: before the gait starts),
    ``(n, 4, 3)`` mm."""
    return command_gait.half_cycle_feet(gait, np.asarray(ticks), PERIOD_S)[0]


def ramp_in_feet(gait: command_gait.HalfGait, n_ramp: int, stance_mm: np.ndarray) -> np.ndarray:
    """The ramp into ``gait``: its deviation from the stance scaled by a smoothstep from 0,
    at the ticks before the gait's start (as a replay's ramp), ``(n_ramp, 4, 3)`` mm."""
    k = np.arange(n_ramp)
    amplitude = _smoothstep(k / max(1, n_ramp))[:, None, None]
    return stance_mm + amplitude * (gait_feet(gait, k - n_ramp) - stance_mm)


def ramp_out_feet(
    gait: command_gait.HalfGait, first_tick: int, n_ramp: int, stance_mm: np.ndarray
) -> np.ndarray:
    """The ramp out of ``gait`` from gait tick ``first_tick`` on, to the stance."""
    j = np.arange(n_ramp)
    amplitude = _smoothstep(1.0 - (j + 1) / max(1, n_ramp))[:, None, None]
    return stance_mm + amplitude * (gait_feet(gait, first_tick + j) - stance_mm)


def checked_frames(
    feet_mm: np.ndarray,
    previous: Optional[Tuple[np.ndarray, np.ndarray]],
    calibration: Optional[Calibration],
    first_sample: int,
    mode: int,
    per_byte: bool,
) -> Tuple[List[List[bytes]], Tuple[np.ndarray, np.ndarray]]:
    """The frames of consecutive samples, checked before any is sent: LEG_POS limits (the
    builder) and every joint step, the first from ``previous`` (the last target sent,
    decoded); the frames and the last target.

    Raises:
        SafetyError: a foot outside LEG_LIMIT, or a step the servos cannot follow.
    """
    frames = [leg_position_frames(f, mode, per_byte) for f in feet_mm]
    joints, feet = sent_targets(frames, calibration)
    start = first_sample
    if previous is not None:
        joints = np.concatenate([previous[0], joints])
        feet = np.concatenate([previous[1], feet])
        start -= 1
    problems = continuity_violations(joints, feet, PERIOD_S, first_sample=start)
    if problems:
        raise SafetyError(
            "a half cycle's targets jump further than the servos can follow, not sent: "
            + "; ".join(problems),
            "report this: the command gait's bounds should make it impossible",
        )
    return frames, (joints[-1:], feet[-1:])


# ---------------------------------------------------------------------------------------
# one decision
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImuReading:
    """The IMU as the registers report it, and when it was read.

    Attributes:
        imu_deg: (roll, pitch, yaw), degrees (float32 registers).
        tick: the gait tick after whose sample it was read (negative in the ramp in).
    """

    imu_deg: Tuple[float, float, float]
    tick: int


def decode_imu(replies: Sequence[bytes], tick: int) -> ImuReading:
    """The reading of a tick's replies, in :data:`IMU_READS` order."""
    roll, pitch, yaw = (bytemaps.decode_float(r) for r in replies[:3])
    return ImuReading((roll, pitch, yaw), int(tick))


@dataclass(frozen=True)
class Decision:
    """One half cycle's decision: what the policy saw, did, and the gait it chose."""

    half: int
    observation: np.ndarray
    action: np.ndarray
    gait: command_gait.HalfGait


@dataclass
class CommandStep:
    """The decisions without I/O: each half cycle's observation, action and gait, as
    ``DogzillaCommand-v0`` steps (its reset observation first, then one per half cycle).

    Attributes:
        policy: the exported actor.
        latency_s: the command latency the observation reports, s.
        gait: the gait decided last (None before the first decision).
        command: the command of the half cycle decided last.
        hold: heading hold (None: the policy sees the commands as asked). Its PI on the
            heading error adds a yaw-rate correction to the command the policy sees,
            inside ``wz_box``: an outer loop the env never runs, so a heading lost over a
            path's turns is walked back (the policy tracks yaw rate, not heading).
        wz_box: the policy's yaw-rate range, rad/s (the correction's room).
    """

    policy: ActorPolicy
    latency_s: float = 0.0
    hold: Optional[HeadingHold] = None
    wz_box: Tuple[float, float] = (-math.inf, math.inf)
    gait: Optional[command_gait.HalfGait] = None
    command: Twist = field(default_factory=Twist)
    prev_action: np.ndarray = field(
        default_factory=lambda: np.zeros(command_gait.ACTION_SIZE, np.float32)
    )
    _yaw_deg: float = 0.0
    _reference_deg: float = 0.0
    _read_tick: int = 0

    def anchor(self, reading: ImuReading) -> None:
        """The heading to hold from here: the reference starts at this reading's yaw."""
        self._yaw_deg = self._reference_deg = float(reading.imu_deg[2])
        self._read_tick = reading.tick
        if self.hold is not None:
            self.hold = HeadingHold(self.hold.gains)
            self.hold.start(self._reference_deg)

    def seen(self, command: Twist, reading: ImuReading, interval_s: float) -> Twist:
        """The command the policy is given: ``command``, its yaw rate corrected by heading
        hold (when on) from ``reading``'s yaw against the reference."""
        if self.hold is None:
            return command
        self.hold.reference_deg = self._reference_deg
        wz = command.wz_radps
        room = (self.wz_box[0] - wz, self.wz_box[1] - wz)
        correction = self.hold.update(float(reading.imu_deg[2]), interval_s, room)
        return Twist(command.vx_mps, command.vy_mps, wz + correction)

    def first(self, reading: ImuReading, command: Twist) -> Decision:
        """The first half cycle's gait for ``command``, from the env's reset observation
        (no yaw change, no heading error, phase 0, no previous action)."""
        self.anchor(reading)
        return self._decide(0, reading, command_gait.HALF_S, command)

    def next(self, half: int, reading: ImuReading, command: Twist) -> Decision:
        """Half cycle ``half``'s gait for ``command`` (``half`` >= 1), from ``reading``,
        taken one tick before the half cycle that ran ends (or earlier when that read was
        lost)."""
        interval_s = max((reading.tick - self._read_tick) * PERIOD_S, PERIOD_S)
        # The reference: the yaw rate commanded meanwhile, integrated from the last read.
        wz = self.command.wz_radps
        self._reference_deg = command_obs.advance_reference_deg(self._reference_deg, wz, interval_s)
        return self._decide(half, reading, interval_s, command)

    def _decide(
        self, half: int, reading: ImuReading, interval_s: float, command: Twist
    ) -> Decision:
        first_tick = int(command_gait.half_cycle_ticks(half, PERIOD_S)[0])
        seen = self.seen(command, reading, interval_s) if half > 0 else command
        obs = command_obs.command_observation(
            (seen.vx_mps, seen.vy_mps, seen.wz_radps),
            reading.imu_deg,
            self._yaw_deg,
            self._reference_deg,
            interval_s,
            first_tick * PERIOD_S / command_gait.PERIOD_S,
            self.prev_action,
            self.latency_s,
        )
        with np.errstate(all="ignore"):  # an overflow is a NotFiniteError, not a warning
            action = np.asarray(self.policy.act(obs), dtype=np.float32)  # as the env keeps it
        action = np.minimum(np.maximum(action, -1.0), 1.0)
        self.gait = command_gait.half_cycle_gait(seen, action, self.gait, half)
        self.command = command
        self.prev_action = action
        self._yaw_deg = float(reading.imu_deg[2])
        self._read_tick = reading.tick
        return Decision(half, obs, action, self.gait)


# ---------------------------------------------------------------------------------------
# the plan, checked before the port opens
# ---------------------------------------------------------------------------------------
class CommandSource(Protocol):
    """Where each half cycle's command comes from: a schedule, or the keys of ``drive``."""

    @property
    def n_halves(self) -> Optional[int]:
        """Half cycles the run decides (None: until :meth:`command` says None)."""

    def command(self, half: int) -> Optional[Twist]:
        """The command of half cycle ``half``, asked when it is decided (None: ramp out)."""


@dataclass(frozen=True)
class Schedule:
    """A fixed schedule: the command of every half cycle (:func:`half_commands`)."""

    commands: Tuple[Twist, ...]

    @property
    def n_halves(self) -> Optional[int]:
        """Half cycles in the schedule."""
        return len(self.commands)

    def command(self, half: int) -> Optional[Twist]:
        """Half cycle ``half``'s command (None after the last)."""
        return self.commands[half] if half < len(self.commands) else None


@dataclass(frozen=True)
class CommandPlan:
    """A command policy's run: ramp in, the half cycles, ramp out.

    Attributes:
        policy: the actor.
        commands: the command of every half cycle, asked as it is decided.
        n_ramp: samples of each ramp.
        stance_mm: where the ramps start and end, ``(4, 3)`` mm.
        latency_s: the command latency the observation reports, s.
        calibration: the robot's geometry and servo zero (None: the assumed ones).
        on_tick: called after every tick's reads with (sample index, report): ``drive``'s
            keys and status line (None: nothing).
        heading_hold: correct the yaw rate the policy is given from the IMU heading
            (:class:`CommandStep`'s ``hold``).
    """

    policy: ActorPolicy
    commands: CommandSource
    n_ramp: int
    stance_mm: np.ndarray
    latency_s: float = 0.0
    calibration: Optional[Calibration] = None
    on_tick: Optional[Callable[[int, Any], None]] = None
    heading_hold: bool = False

    @property
    def period_s(self) -> float:
        """The sample period, s."""
        return PERIOD_S

    @property
    def n_halves(self) -> Optional[int]:
        """Half cycles the policy decides (None: until the commands end)."""
        return self.commands.n_halves

    @property
    def n_samples(self) -> int:
        """Every sample the run sends (0: not known in advance)."""
        n = self.n_halves
        return 0 if n is None else 2 * self.n_ramp + gait_ticks(n)

    def sample_frames(self, mode: int, per_byte: bool) -> List[bytes]:
        """The frames of one sample (the budget's motion part)."""
        return leg_position_frames(self.stance_mm, mode, per_byte)

    def step(self) -> CommandStep:
        """A fresh decision state for this run."""
        hold = HeadingHold() if self.heading_hold else None
        wz_box = command_box(self.policy)[2]
        return CommandStep(self.policy, self.latency_s, hold=hold, wz_box=wz_box)


def ramp_samples(ramp_s: float) -> int:
    """Samples of a ramp of ``ramp_s``.

    Raises:
        ParameterError: a ramp that is not a time in (0, 10] s.
    """
    if not (math.isfinite(ramp_s) and 0.0 < ramp_s <= 10.0):
        raise ParameterError(
            f"--ramp {ramp_s:g} s: a command policy starts and ends on a ramp of (0, 10] s",
            "e.g. --ramp 1",
        )
    return max(1, int(round(ramp_s / PERIOD_S)))


def plan_command_loop(
    policy: ActorPolicy,
    segments: Sequence[Segment],
    *,
    ramp_s: float,
    stance_mm: Any = (0.0, 0.0, 105.0),
    latency_s: float = 0.0,
    calibration: Optional[Calibration] = None,
    heading_hold: bool = True,
) -> CommandPlan:
    """The run's plan; the ramps of the first and last command's nominal gait (the action
    at the middle of its box) checked as a replay (:func:`require_ramps`).

    The gaits the policy chooses are safe by construction (:mod:`~dogzilla_gait.policies.
    command_gait`); on the robot each half cycle's samples and the ramps of the gaits it
    chose are checked again before they are sent.

    Raises:
        ParameterError: a ramp that is not a positive time.
        SafetyError: a nominal ramp breaks a limit or a servo step.
    """
    n_ramp = ramp_samples(ramp_s)
    commands = tuple(half_commands(segments))
    stance = np.broadcast_to(np.asarray(stance_mm, dtype=float), (4, 3)).copy()
    plan = CommandPlan(
        policy, Schedule(commands), n_ramp, stance, float(latency_s), calibration,
        heading_hold=heading_hold,
    )  # fmt: skip
    end = gait_ticks(len(commands))
    require_ramps(commands[0], [(commands[-1], end)], n_ramp, stance, calibration)
    return plan


def require_ramps(
    first: Twist,
    lasts: Sequence[Tuple[Twist, int]],
    n_ramp: int,
    stance_mm: np.ndarray,
    calibration: Optional[Calibration] = None,
) -> None:
    """Check, as a replay, the ramp into ``first``'s nominal gait (the action at the middle
    of its box) with its first cycle, and for each (command, end tick) of ``lasts`` its
    nominal gait's last cycle before the end tick with the ramp out from there.

    Raises:
        SafetyError: a nominal ramp breaks a limit or a servo step.
    """
    middle = np.zeros(command_gait.ACTION_SIZE)
    one_cycle = np.arange(int(round(command_gait.PERIOD_S / PERIOD_S)))
    gait = command_gait.half_cycle_gait(first, middle)
    runs = [np.concatenate([ramp_in_feet(gait, n_ramp, stance_mm), gait_feet(gait, one_cycle)])]
    for command, end in lasts:
        gait = command_gait.half_cycle_gait(command, middle)
        before = gait_feet(gait, end - len(one_cycle) + one_cycle)
        runs.append(np.concatenate([before, ramp_out_feet(gait, end, n_ramp, stance_mm)]))
    for feet in runs:
        phases = np.full(len(feet), PHASE_GAIT)
        require_safe(ReplayPlan(gait.params, PERIOD_S, feet, phases, calibration=calibration))


def command_tick_budget(plan: CommandPlan, mode: int, per_byte: bool, baudrate: int) -> LinkBudget:
    """The line's load of one tick: the sample's frames, then the three IMU reads awaited."""
    return tick_link_budget(plan.sample_frames(mode, per_byte), PERIOD_S, IMU_READS, baudrate)
