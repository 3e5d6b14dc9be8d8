"""The closed loop on the robot: a residual policy acting every tick on what the wire reads.

``dogzilla-gait deploy GAIT.json --policy policy.npz`` runs a policy exported from
``DogzillaResidual-v0`` on the robot. Every tick (the policy's control period):

1. at the tick's absolute deadline ``t0 + k * period`` the foot targets computed for it are
   sent (one LEG_POS frame), after the same checks as a replay: LEG_LIMIT and the servo
   step from the targets sent before (the first from the pose read back);
2. the registers the policy observes are read (IMU roll and pitch, and the twelve servo
   angles when its layout holds them), one request each, its reply awaited within the
   first :data:`READ_WINDOW` of the tick (a reply that misses it leaves the tick on the
   reading before: a stale tick); these reads are the link's heartbeat too
   (:class:`_SensingWatch`), so silence and a garbled link end the loop as they end a
   replay;
3. :class:`ClosedLoopStep`, the pure part, turns those readings into the observation with
   :func:`~dogzilla_gait.policies.residual_obs.residual_observation` (the function the env
   builds its observation with), runs the numpy actor, and adds the residuals to the gait
   table's feet at the driver's own phase (:mod:`dogzilla_gait.policies.residual`): the
   targets of the next tick.

What is read after tick ``t``'s send acts at tick ``t + 1``: the wire delivers a reading
one tick late, which is the env's ``obs_latency_ticks = 1``; a policy trained with more
latency gets the rest from a :class:`~dogzilla_gait.policies.residual_obs.WireDelay`, and
one trained with none is refused (the wire cannot give it).

Around the loop the replay's ramps: in from the feet read back after the stand command to
the gait table at phase 0 (the samples of :func:`~dogzilla_gait.deploy.plan.plan_replay`),
out from the last targets to the stance. Stop and stand on every way out is the driver's
and the replay's machinery (:mod:`dogzilla_gait.deploy.replay`: watchdog, link watch,
``safe_stop``); a policy output that is not finite, or a target that breaks a limit, stops
the loop there (stop and stand sent) and raises SafetyError.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy import protocol as P
from dogzilla_gait.deploy.driver import Dogzilla
from dogzilla_gait.deploy.frames import (
    continuity_violations,
    feet_of_servo_deg,
    leg_position_frames,
    sent_targets,
)
from dogzilla_gait.deploy.link_budget import LinkBudget
from dogzilla_gait.deploy.plan import PHASE_RAMP_IN, _smoothstep, plan_replay, require_safe
from dogzilla_gait.deploy.replay import (
    CONFIRM_S,
    ENDS_EARLY,
    GARBLED_TIMEOUT_S,
    SEND_MARGIN_S,
    ReplayReport,
    _LinkLost,
    _LinkWatch,
    _wait_for,
    _Watchdog,
    ended_early,
    stop_at_the_end,
)
from dogzilla_gait.errors import ArtifactError, LinkError, ParameterError, SafetyError
from dogzilla_gait.policies import residual as R
from dogzilla_gait.policies import residual_obs as O
from dogzilla_gait.policies.actor import ActorPolicy
from dogzilla_gait.policies.calibration import Calibration
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import GaitFile
from dogzilla_gait.policies.kinematics import LEGS, servo_to_joint

ACTS_EVERY_TICK = "control_tick"
# Ticks in a row that may act on an old reading (a reply lost or late) before the loop
# stops: at least this many, and as many as the link watch's budgets hold (silence, and
# the longest time without a valid reply).
MIN_STALE_TICKS = 3
READ_WINDOW = 0.6  # of a tick, from its send: the time its reads may take
STARTING_READS = 3  # attempts at the first reading, before the schedule starts
_REEXPORT = "export a DogzillaResidual-v0 run: dogzilla-gait export RUN_DIR --policy FILE.npz"


# ---------------------------------------------------------------------------------------
# what the policy observes, and what the wire must carry for it
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorRead:
    """One register read a tick makes: name, first register, bytes asked for."""

    name: str
    address: int
    n: int

    @property
    def bytes_out(self) -> int:
        """The request's bytes."""
        return len(P.encode_read(self.address, self.n))

    @property
    def bytes_in(self) -> int:
        """The awaited reply's bytes."""
        return len(P.encode_reply(self.address, bytes(self.n)))


IMU_READS: Tuple[SensorRead, ...] = (
    SensorRead("IMU_ROLL", P.IMU_ROLL, P.FLOAT_LEN),
    SensorRead("IMU_PITCH", P.IMU_PITCH, P.FLOAT_LEN),
)
SERVO_READ = SensorRead("MOTOR_ANGLE", P.MOTOR_ANGLE, P.N_MOTORS)


@dataclass(frozen=True)
class LoopLayout:
    """What an exported residual policy needs of the robot, checked against its metadata.

    Attributes:
        actions: the residual action its action layout describes.
        servo_readback: it observes the twelve servo angles.
        latency_ticks: how late (ticks) its observation was in training.
        period_s: its control period, s.
    """

    actions: R.ResidualAction
    servo_readback: bool
    latency_ticks: int
    period_s: float

    @property
    def reads(self) -> Tuple[SensorRead, ...]:
        """The register reads of one tick."""
        return IMU_READS + ((SERVO_READ,) if self.servo_readback else ())


def _residual_bounds(fields: Sequence[dict]) -> Tuple[Tuple[float, float, float], float]:
    """The residual bounds (x, y, z mm) and phase-rate bound an action layout declares."""
    by_name = {f["name"]: float(f["high"]) for f in fields}
    first = LEGS[0].name
    bounds = tuple(by_name.get(f"{first}_d{axis}_mm", 0.0) for axis in R.AXES)
    return (bounds[0], bounds[1], bounds[2]), by_name.get(R.PHASE_RATE_FIELD, 0.0)


def loop_layout(policy: ActorPolicy) -> LoopLayout:
    """Check that the driver can run ``policy`` in the closed loop; what it needs.

    The policy must act every control tick on an action layout of foot residuals (and a
    phase rate) and observe nothing the driver cannot read through the wire: the layout
    of :func:`~dogzilla_gait.policies.residual_obs.observation_layout`, entry by entry
    with its scale.

    Raises:
        ArtifactError: a policy of another kind, or an entry the driver cannot read.
    """
    meta = policy.metadata
    if meta.get("acts_every") != ACTS_EVERY_TICK:
        raise ArtifactError(
            f"the policy ({meta.get('env_id')}) acts every {meta.get('acts_every')}, not every "
            "control tick: it chooses a gait, it does not close a loop",
            "deploy its gait file without --policy, or " + _REEXPORT,
        )
    fields = meta["action"]["fields"]
    residual_mm, rate = _residual_bounds(fields)
    declared = [(f["name"], float(f["low"]), float(f["high"])) for f in fields]
    if not (0.0 <= rate < 1.0) or declared != R.action_layout(residual_mm, rate):
        raise ArtifactError(
            f"the policy's action ({', '.join(f['name'] for f in fields)}) is not foot "
            "residuals the driver can add to the gait table",
            _REEXPORT,
        )
    actions = R.ResidualAction(residual_mm, rate)
    observed = [(f["name"], float(f["scale"])) for f in meta["observation"]["fields"]]
    readable = {}
    for servo in (False, True):
        layout = O.observation_layout(actions.names, servo)
        readable[servo] = [(name, float(scale)) for name, _, scale in layout]
    servo_readback = observed == readable[True]
    if not servo_readback and observed != readable[False]:
        known = dict(readable[True])
        bad = next(
            (name for name, scale in observed if known.get(name) != scale),
            f"entry {len(readable[False])} (the layout is longer or shorter than readable)",
        )
        raise ArtifactError(
            f"the policy observes {bad}, which the driver cannot read through the wire (it "
            "reads IMU roll and pitch, the servo angles and keeps the speed, phase and last "
            "action itself)",
            "train the policy on DogzillaResidual-v0's observation, then " + _REEXPORT,
        )
    latency = meta["observation"].get("latency_ticks", 1)
    if isinstance(latency, bool) or not isinstance(latency, int) or latency < 1:
        raise ArtifactError(
            f"the policy was trained with observation latency {latency!r} ticks; the wire "
            "delivers a reading one tick after it is read, at the earliest",
            "train with obs_latency_ticks: 1 (or more), then " + _REEXPORT,
        )
    return LoopLayout(actions, servo_readback, latency, float(meta["control_period_s"]))


def check_trajectory_generator(policy: ActorPolicy, gait: GaitFile, gait_path: str) -> None:
    """Refuse a gait file whose rows are not the ones the policy was trained on.

    The residuals are corrections of one trajectory generator; on another they are noise.
    A policy without a recorded trajectory generator makes no claim to check.

    Raises:
        ArtifactError: the rows differ.
    """
    trained = policy.metadata.get("trajectory_generator")
    if not isinstance(trained, dict):
        return
    mine = gait.to_dict()
    keys = ("per_speed",) + tuple(GaitParams().to_dict())
    if all(trained.get(k) == mine.get(k) for k in keys):
        return
    raise ArtifactError(
        f"{gait_path} is not the gait table the policy was trained on (its metadata's "
        "trajectory_generator differs)",
        "deploy the policy with the gait file of its training config (env.gait_file)",
    )


def tick_link_budget(
    sample_frames: Sequence[bytes],
    period_s: float,
    reads: Sequence[SensorRead],
    baudrate: int = P.BAUDRATE,
) -> LinkBudget:
    """The line's load of one closed-loop tick: the sample's frames, then each read awaited.

    The reads are the tick's heartbeat (one LinkBudget "heartbeat read" per register
    read), so the line time is the replay's formula of
    :mod:`dogzilla_gait.deploy.link_budget`.
    """
    return LinkBudget(
        period_s=float(period_s),
        motion_frames=len(sample_frames),
        motion_bytes=sum(len(f) for f in sample_frames),
        heartbeat_reads=len(reads),
        heartbeat_out=sum(r.bytes_out for r in reads),
        heartbeat_in=sum(r.bytes_in for r in reads),
        baudrate=int(baudrate),
    )


def budget_lines(budget: LinkBudget, reads: Sequence[SensorRead]) -> List[str]:
    """What a tick sends and awaits, for ``--dry-run`` and the start of a run."""
    ms = budget.gap_s * 1000
    lines = [
        f"closed-loop tick every {budget.period_s * 1000:.1f} ms at {budget.baudrate} baud:",
        f"  send  LEG_POS: {budget.motion_bytes} B out in {budget.motion_frames} frame(s)",
    ]
    for r in reads:
        lines.append(
            f"  read  {r.name} (0x{r.address:02X}, {r.n} B): {r.bytes_out} B out, "
            f"reply of {r.bytes_in} B awaited"
        )
    lines.append(
        f"  total {budget.bytes_out} B out, {budget.bytes_in} B in, {budget.commands} commands "
        f"{ms:g} ms apart: {budget.tick_s * 1000:.2f} ms of the line = "
        f"{100 * budget.load:.1f} % of the period"
    )
    return lines


def require_observable(budget: LinkBudget, reads: Sequence[SensorRead]) -> None:
    """Refuse (SafetyError, nothing sent) a tick whose reads do not fit in its period."""
    if budget.fits:
        return
    names = ", ".join(r.name for r in reads)
    fix = f"run at a period of at least {budget.tick_s * 1000:.1f} ms (train it so, --period)"
    if budget.motion_frames > 1:
        fix = "send each sample as one block frame (drop --per-byte)"
    raise SafetyError(
        f"the policy's observation ({names}) cannot be read within the "
        f"{budget.period_s * 1000:.1f} ms period: a tick needs {budget.tick_s * 1000:.2f} ms "
        f"of the line ({budget.bytes_out} B out, {budget.bytes_in} B in at "
        f"{budget.baudrate} baud, {budget.commands} commands), nothing was sent",
        fix,
    )


# ---------------------------------------------------------------------------------------
# the pure per-tick step
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Reading:
    """One tick's readings as the registers give them.

    Attributes:
        imu_deg: IMU (roll, pitch), degrees (float32 registers).
        servo_rad: the twelve joint angles of the servo read-back (rad, actuator order),
            or None when not read.
    """

    imu_deg: np.ndarray
    servo_rad: Optional[np.ndarray] = None


def decode_reading(replies: Sequence[bytes], calibration: Optional[Calibration] = None) -> Reading:
    """The :class:`Reading` of a tick's replies, in :attr:`LoopLayout.reads` order."""
    imu = np.array([P.decode_float(replies[0]), P.decode_float(replies[1])])
    servo = None
    if len(replies) > 2:
        angles = P.decode_motor_angles(replies[2])
        servo = servo_to_joint(angles, calibration).reshape(-1)
    return Reading(imu, servo)


@dataclass(frozen=True)
class TickResult:
    """What one closed-loop step decided.

    Attributes:
        feet_mm: foot targets (4, 3) mm, vendor leg frame, inside LEG_LIMIT.
        residual_mm: the policy's residuals (4, 3) mm.
        phase_rate: its phase-rate change.
        phase: the trajectory generator's phase the targets are at, cycles.
        observation: what the policy saw.
        action: its action in [-1, 1].
    """

    feet_mm: np.ndarray
    residual_mm: np.ndarray
    phase_rate: float
    phase: float
    observation: np.ndarray
    action: np.ndarray


class ClosedLoopStep:
    """The closed loop without I/O: readings in, foot targets out, as the env steps.

    Args:
        policy: the exported actor.
        layout: its :func:`loop_layout`.
        params: the trajectory generator (the gait-file row at ``target_speed_mps``).
        target_speed_mps: the commanded speed V_ref, m/s.
        first: the reading the loop starts from (the env's reading after settling).
    """

    def __init__(
        self,
        policy: ActorPolicy,
        layout: LoopLayout,
        params: GaitParams,
        target_speed_mps: float,
        first: Reading,
    ) -> None:
        self.policy = policy
        self.layout = layout
        self.params = params
        self.target_speed_mps = float(target_speed_mps)
        self.table = R.trajectory_table(params)
        self.phase = 0.0
        self.prev_action = np.zeros(layout.actions.size, dtype=np.float32)
        self.last_residual_mm = np.zeros((len(LEGS), 3))
        packed = self._pack(first)
        # The wire delays one tick itself; the rest of the trained latency is added here.
        self._delay = O.WireDelay(layout.latency_ticks - 1, packed)
        self._seen = self._seen_before = packed

    def _pack(self, reading: Reading) -> np.ndarray:
        parts = [np.asarray(reading.imu_deg, dtype=np.float64).reshape(2)]
        if self.layout.servo_readback:
            if reading.servo_rad is None:
                raise ValueError("the policy observes the servo angles: read them")
            parts.append(np.asarray(reading.servo_rad, dtype=np.float64).reshape(-1))
        return np.concatenate(parts)

    def observe(self, reading: Reading) -> None:
        """A new reading has come through the wire."""
        self._seen_before = self._seen
        self._seen = self._delay.push(self._pack(reading))

    def observation(self) -> np.ndarray:
        """The observation the policy gets now (the env's function, the env's inputs)."""
        seen = self._seen
        return O.residual_observation(
            seen[:2],
            self._seen_before[:2],
            self.layout.period_s,
            np.asarray(self.target_speed_mps),
            np.asarray(self.phase),
            self.prev_action,
            seen[2:] if self.layout.servo_readback else None,
        )

    def act(self) -> TickResult:
        """This tick's targets from the policy; the phase moves on one tick.

        Raises:
            NotFiniteError: the observation or the action is NaN or inf (nothing to send).
        """
        obs = self.observation()
        with np.errstate(all="ignore"):  # an overflow is a NotFiniteError, not a warning
            action = np.asarray(self.policy.act(obs), dtype=np.float32)  # as the env keeps it
        residual, rate = self.layout.actions.split(action)
        phase = self.phase
        feet = R.residual_feet(R.table_feet(self.table, phase), residual)
        self.phase = R.advance_phase(phase, self.layout.period_s, self.params.period_s, rate)
        self.prev_action = np.minimum(np.maximum(action, -1.0), 1.0)
        self.last_residual_mm = residual
        return TickResult(feet, residual, rate, phase, obs, self.prev_action)

    def ramp_out(self, amplitude: float, stance_mm: np.ndarray) -> np.ndarray:
        """Feet of a ramp-out tick: the gait with the last residuals, scaled towards the
        stance by ``amplitude`` (1 the gait, 0 the stance); the phase runs at rate 0."""
        gait = R.residual_feet(R.table_feet(self.table, self.phase), self.last_residual_mm)
        self.phase = R.advance_phase(self.phase, self.layout.period_s, self.params.period_s, 0.0)
        # between two points inside LEG_LIMIT, so inside it too
        return stance_mm + amplitude * (gait - stance_mm)


# ---------------------------------------------------------------------------------------
# the plan: checked before any port is opened
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ClosedLoopPlan:
    """A closed loop's schedule: ramp in, ``n_ticks`` policy ticks, ramp out.

    Attributes:
        policy: the actor.
        layout: its :func:`loop_layout`.
        params: the trajectory generator row.
        target_speed_mps: V_ref, m/s.
        period_s: the tick, s (the policy's control period).
        ramp_in_mm: ``(n_ramp, 4, 3)`` the ramp from the stance to the table at phase 0.
        n_ticks: policy ticks.
        stance_mm: the stance the ramps start and end at, ``(4, 3)`` mm.
        calibration: the robot's geometry and servo zero (None: the assumed ones).
    """

    policy: ActorPolicy
    layout: LoopLayout
    params: GaitParams
    target_speed_mps: float
    period_s: float
    ramp_in_mm: np.ndarray
    n_ticks: int
    stance_mm: np.ndarray
    calibration: Optional[Calibration] = None

    @property
    def n_ramp(self) -> int:
        """Samples of each ramp."""
        return int(self.ramp_in_mm.shape[0])

    @property
    def n_samples(self) -> int:
        """Every sample the loop sends."""
        return 2 * self.n_ramp + self.n_ticks

    @property
    def ramp_out_amplitudes(self) -> np.ndarray:
        """The ramp-out's gait amplitudes (the replay's smoothstep, reversed)."""
        return _smoothstep(np.arange(self.n_ramp) / max(1, self.n_ramp))[::-1]

    def first_frames(self, mode: int = P.MODE_WRITE, per_byte: bool = False) -> List[bytes]:
        """The frames of one sample (the budget's motion part)."""
        return leg_position_frames(self.stance_mm, mode, per_byte)


def plan_closed_loop(
    policy: ActorPolicy,
    layout: LoopLayout,
    params: GaitParams,
    target_speed_mps: float,
    *,
    cycles: Optional[float] = None,
    duration_s: Optional[float] = None,
    ramp_s: float = 1.0,
    stance_mm: Any = (0.0, 0.0, 105.0),
    calibration: Optional[Calibration] = None,
) -> ClosedLoopPlan:
    """The closed loop's plan; the open-loop replay of the same table checked first.

    The ramps are the replay's (:func:`~dogzilla_gait.deploy.plan.plan_replay` at the
    policy's period), and the open-loop gait between them must pass
    :func:`~dogzilla_gait.deploy.plan.require_safe`: a table the servos cannot follow is
    refused before the policy adds anything.

    Raises:
        ParameterError: a bad speed, length or ramp.
        SafetyError: the open-loop table breaks a limit or a servo step.
    """
    if not (math.isfinite(target_speed_mps) and target_speed_mps >= 0):
        raise ParameterError(f"--speed {target_speed_mps} is not a forward speed", "e.g. 0.1")
    period = layout.period_s
    replay = plan_replay(
        params,
        period,
        cycles=cycles,
        duration_s=duration_s,
        ramp_s=ramp_s,
        stance_mm=stance_mm,
        calibration=calibration,
    )
    require_safe(replay)
    ramp = replay.feet_mm[replay.phase == PHASE_RAMP_IN]
    n_ticks = replay.n_samples - 2 * len(ramp)
    stance = np.broadcast_to(np.asarray(stance_mm, dtype=float), (len(LEGS), 3)).copy()
    return ClosedLoopPlan(
        policy, layout, params, float(target_speed_mps), period, ramp, n_ticks, stance, calibration
    )


# ---------------------------------------------------------------------------------------
# the loop on the robot
# ---------------------------------------------------------------------------------------
@dataclass
class ClosedLoopReport(ReplayReport):
    """A replay's report, and what the policy did.

    Attributes:
        stale_ticks: ticks that acted on a reading older than the last tick's.
        times_s: send time of every policy tick, s (monotonic).
        residuals_mm: the residuals of every policy tick, ``(4, 3)`` mm each.
        phase_rates: its phase-rate change per tick.
        imu_deg: the (roll, pitch) reading each policy tick acted on, degrees.
    """

    stale_ticks: int = 0
    times_s: List[float] = field(default_factory=list)
    residuals_mm: List[np.ndarray] = field(default_factory=list)
    phase_rates: List[float] = field(default_factory=list)
    imu_deg: List[np.ndarray] = field(default_factory=list)

    def summary(self) -> str:
        """The replay's lines, and the policy's."""
        lines = [super().summary()]
        if self.residuals_mm:
            r = np.abs(np.asarray(self.residuals_mm))
            lines.append(
                f"policy ticks {len(self.residuals_mm)}: |residual| mean {r.mean():.2f} mm, "
                f"max {r.max():.2f} mm; phase rate {np.mean(self.phase_rates):+.3f} mean; "
                f"{self.stale_ticks} ticks on a stale reading"
            )
        return "\n".join(lines)


class _SensingWatch(_LinkWatch):
    """The replay's link watch whose heartbeat is the policy's own reads (one per register).

    A tick's reads either all arrive (:attr:`fresh` holds their replies) or the tick acts
    on the last complete reading; any valid reply is a sign of life.
    """

    def __init__(self, reads: Sequence[SensorRead], read_window_s: float, *args: Any) -> None:
        super().__init__(*args)
        self.reads = tuple(reads)
        self.read_window_s = read_window_s
        self.fresh: Optional[List[bytes]] = None

    def beat(self, until: float) -> bool:
        # The reads keep to the first part of the tick: the policy's step and the next
        # send get the rest, so a slow reply costs a stale reading, never a late send.
        until = min(until, self.clock() + self.read_window_s)
        self.report.heartbeats += 1
        replies: List[bytes] = []
        for read in self.reads:
            # One request per register and tick, its reply awaited to the end of the
            # window (the budget's count): a late reply still counts, a re-sent request
            # would throw it away.
            window = max(until - self.clock(), 1e-4)
            data = self.driver.poll(read.address, read.n, until, attempt_s=window)
            if data is None:
                break
            replies.append(data)
            self.last_ok = self.report.last_reply_t = self.clock()
        if len(replies) == len(self.reads):
            self.fresh = replies
            return True
        self.report.heartbeat_failures += 1
        return bool(replies)


class _Halt(Exception):
    """A safety stop inside the loop (kept until stop and stand are out)."""

    def __init__(self, error: SafetyError) -> None:
        super().__init__(error.cause)
        self.error = error


def run_closed_loop(
    driver: Dogzilla,
    plan: ClosedLoopPlan,
    *,
    link_timeout_s: Optional[float] = None,
    garbled_timeout_s: float = GARBLED_TIMEOUT_S,
    lead_s: float = 0.02,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_tick: Optional[Callable[[int, Optional[TickResult]], None]] = None,
) -> ClosedLoopReport:
    """Run the plan on the robot: a drift-free schedule, reads, policy, checked sends.

    Args:
        driver: an open :class:`~dogzilla_gait.deploy.driver.Dogzilla` (its last servo
            read, after the stand, is where the first servo step is checked from).
        plan: from :func:`plan_closed_loop`.
        link_timeout_s: silence budget (default one period).
        garbled_timeout_s: longest time without a valid reply, s.
        lead_s: time from the call to the first deadline, s.
        clock: monotonic clock, s.
        sleep: sleep function, s.
        on_tick: called with (sample index, the policy's step or None) after each send.

    Returns:
        The report (``completed`` False when the link was lost or deploy was paused).
        SessionEnded propagates after stop and stand were sent.

    Raises:
        SafetyError: the tick's reads do not fit in the period (nothing sent); or, after
            stop and stand were sent, a policy output that is not finite, a target outside
            LEG_LIMIT or a servo step the servos cannot follow (the message says which).
    """
    period = plan.period_s
    reads = plan.layout.reads
    mode, per_byte = driver.write_mode, driver.per_byte
    require_observable(
        tick_link_budget(plan.first_frames(mode, per_byte), period, reads, driver.baudrate), reads
    )
    report = ClosedLoopReport(planned=plan.n_samples, period_s=period)
    timeout = period if link_timeout_s is None else float(link_timeout_s)
    stale_limit = max(MIN_STALE_TICKS, int(math.ceil(max(timeout, garbled_timeout_s) / period)))
    confirm_s = min(CONFIRM_S, period / 4.0)
    watch = _SensingWatch(
        reads, READ_WINDOW * period, driver, report, timeout, confirm_s, garbled_timeout_s, clock
    )
    # Where the servos are: the stance read back after the stand (when it was read).
    start = driver.last_servo_read_deg
    previous: Optional[Tuple[np.ndarray, np.ndarray]] = None
    if start is not None:
        previous = (
            servo_to_joint(np.asarray(start, dtype=float), plan.calibration)[None],
            feet_of_servo_deg(start, plan.calibration)[None],
        )
    outs = plan.ramp_out_amplitudes
    halt: Optional[SafetyError] = None
    retries0 = driver.stats.retries
    try:
        # The reading the loop starts from (the env's reading after settling): before the
        # schedule, so each attempt may wait as long as a read of the vendor library.
        watch.read_window_s = garbled_timeout_s
        for _ in range(STARTING_READS):
            if watch.beat(clock() + garbled_timeout_s) and watch.fresh is not None:
                break
        else:
            raise _LinkLost(f"no reply to the policy's reads ({_names(reads)}) before the start")
        watch.read_window_s = READ_WINDOW * period
        dog = _Watchdog(clock, period, watch.resume)  # this process's time from here
        step = ClosedLoopStep(
            plan.policy,
            plan.layout,
            plan.params,
            plan.target_speed_mps,
            decode_reading(watch.fresh, plan.calibration),
        )
        stale = 0
        t0 = clock() + lead_s
        for k in range(plan.n_samples):
            tick: Optional[TickResult] = None
            if k < plan.n_ramp:
                frames = leg_position_frames(plan.ramp_in_mm[k], mode, per_byte)
            else:
                frames, tick = _next_frames(k, plan, step, outs, mode, per_byte)
            previous = _check_step(frames, previous, plan, k)
            deadline = t0 + k * period
            _wait_for(deadline, watch, dog, sleep)
            report.send_times.append(driver.write_frames(frames))
            report.deadlines.append(deadline)
            report.sent = k + 1
            if tick is not None:
                _log(report, tick, report.send_times[-1])
            if on_tick is not None:
                on_tick(k, tick)
            if k + 1 == plan.n_samples:
                break
            watch.fresh = None
            watch.beat_by(deadline + period - SEND_MARGIN_S, dog)
            if watch.fresh is not None:
                step.observe(decode_reading(watch.fresh, plan.calibration))
                stale = 0
                continue
            stale += 1
            report.stale_ticks += int(plan.n_ramp <= k + 1 < plan.n_ramp + plan.n_ticks)
            if stale > stale_limit:
                raise _LinkLost(
                    f"the robot left the policy's reads ({_names(reads)}) unanswered "
                    f"for {stale} ticks"
                )
        report.completed = True
    except _Halt as exc:
        halt = exc.error
        report.reason = exc.error.cause
    except ENDS_EARLY as exc:
        ended_early(report, exc)
    finally:
        stop_at_the_end(driver, report, clock, retries0)
    if halt is not None:
        raise SafetyError(
            f"the closed loop stopped after {report.sent} of {report.planned} samples: "
            f"{halt.cause}; {report.stop_message}",
            halt.fix,
        )
    return report


def _names(reads: Sequence[SensorRead]) -> str:
    return ", ".join(r.name for r in reads)


def _next_frames(
    k: int,
    plan: ClosedLoopPlan,
    step: ClosedLoopStep,
    outs: np.ndarray,
    mode: int,
    per_byte: bool,
) -> Tuple[List[bytes], Optional[TickResult]]:
    """The frames of sample ``k`` after the ramp-in: the policy's, or the ramp-out's."""
    j = k - plan.n_ramp - plan.n_ticks
    try:
        if j < 0:
            tick = step.act()
            return leg_position_frames(tick.feet_mm, mode, per_byte), tick
        return leg_position_frames(
            step.ramp_out(float(outs[j]), plan.stance_mm), mode, per_byte
        ), None
    except SafetyError as exc:  # NotFiniteError, a limit: nothing of it is sent
        raise _Halt(exc) from None


def _check_step(
    frames: List[bytes],
    previous: Optional[Tuple[np.ndarray, np.ndarray]],
    plan: ClosedLoopPlan,
    k: int,
) -> Tuple[np.ndarray, np.ndarray]:
    """The servo step from the targets sent last to these (decoded bytes), or _Halt."""
    joints, feet = sent_targets([frames], plan.calibration)
    if previous is not None:
        problems = continuity_violations(
            np.concatenate([previous[0], joints]),
            np.concatenate([previous[1], feet]),
            plan.period_s,
            first_sample=k - 1,
        )
        if problems:
            raise _Halt(
                SafetyError(
                    "a target jumps further than the servos can follow, not sent: "
                    + "; ".join(problems),
                    "retrain with a smaller residual_mm or action_rate_weight higher, or "
                    "deploy the gait without --policy",
                )
            )
    return joints, feet


def _log(report: ClosedLoopReport, tick: TickResult, t: float) -> None:
    report.times_s.append(t)
    report.residuals_mm.append(tick.residual_mm.copy())
    report.phase_rates.append(tick.phase_rate)
    report.imu_deg.append(
        np.degrees(np.asarray(tick.observation[:2], dtype=float) * O.ANGLE_SCALE_RAD)
    )


# ---------------------------------------------------------------------------------------
# the command: deploy GAIT.json --policy POLICY.npz
# ---------------------------------------------------------------------------------------
def deploy_policy(args: Any, gait: GaitFile, params: GaitParams, calibration: Any) -> int:
    """``deploy GAIT.json --policy POLICY.npz``: everything checked, then the closed loop.

    The policy file (schema, model hash, a layout the driver can read, the gait table it
    was trained on), the plan (the open-loop table inside the limits) and the link budget
    of a tick are checked before the port is opened; ``--dry-run`` stops there.
    """
    from dogzilla_gait.deploy import commands as C
    from dogzilla_gait.errors import ConfigError
    from dogzilla_gait.policies.actor import check_model_hash, load_policy
    from dogzilla_gait.policies.gait_file import model_hash

    policy = load_policy(args.policy)
    layout = loop_layout(policy)
    check_trajectory_generator(policy, gait, args.gait)
    if args.command != "feet":
        raise ConfigError(
            "--policy corrects foot targets (LEG_POS); --command motors cannot carry them",
            "drop --command motors",
        )
    if args.speed is None:
        raise ParameterError(
            "--policy needs the commanded speed it observes", "give --speed, e.g. --speed 0.1"
        )
    if args.period is not None and abs(args.period - layout.period_s) > 1e-9:
        raise ParameterError(
            f"--period {args.period:g}: the policy acts every {layout.period_s:g} s, the "
            "control period it was trained at",
            "drop --period",
        )
    current = None
    try:
        current = model_hash()
    except ArtifactError as exc:
        C._warn(f"cannot compute this install's model hash ({exc.cause}): policy not checked")
    if current is not None:
        check_model_hash(policy, current, args.allow_model_mismatch)
        if policy.model_hash not in (None, current):
            C._warn(f"the policy was trained on model {policy.model_hash}: running anyway")

    def make_plan(stance_mm: Any = (0.0, 0.0, 105.0)) -> ClosedLoopPlan:
        return plan_closed_loop(
            policy,
            layout,
            params,
            float(args.speed),
            cycles=args.cycles,
            duration_s=args.duration,
            ramp_s=args.ramp,
            stance_mm=stance_mm,
            calibration=calibration,
        )

    plan = make_plan()  # checked before any port is opened
    C._check_model_hash(gait.model_hash, args.allow_model_mismatch)
    names = policy.action_fields
    print(
        f"policy {args.policy}: {policy.metadata['env_id']}, {len(policy.obs_fields)} "
        f"observations ({'IMU and servo angles' if layout.servo_readback else 'IMU'}, "
        f"{layout.latency_ticks} tick late), {len(names)} actions; on {args.gait} at "
        f"{args.speed:g} m/s (T = {params.period_s:g} s): {plan.n_ticks} policy ticks every "
        f"{layout.period_s * 1000:.1f} ms between ramps of {plan.n_ramp} samples"
    )
    budget = tick_link_budget(
        plan.first_frames(args.write_mode, args.per_byte), layout.period_s, layout.reads
    )
    for line in budget_lines(budget, layout.reads):
        C._say(line)
    require_observable(budget, layout.reads)
    if args.dry_run:
        print("dry run: the policy's targets depend on what it reads; port not opened")
        return 0
    if not args.port:
        raise LinkError("no --port given", "pass --port /dev/ttyAMA0 (or --dry-run)")
    return C._deploy_on_robot(args, make_plan, calibration, run=run_closed_loop)
