"""The closed loop's pure parts: what a policy reads, its tick's link budget, the step, the plan.

:mod:`dogzilla_gait.deploy.closed_loop.loop` runs them on the robot (its docstring says how a
tick goes); everything here is arithmetic on the policy file, the gait table and the
replies' bytes, so a test reaches it without a port.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.replay.plan import PHASE_RAMP_IN, _smoothstep, plan_replay, require_safe
from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.deploy.wire.frames import (
    leg_position_frames,
)
from dogzilla_gait.deploy.wire.link_budget import LinkBudget
from dogzilla_gait.errors import ArtifactError, ParameterError, SafetyError
from dogzilla_gait.policies import residual, residual_obs
from dogzilla_gait.policies.actor_net import ActorPolicy
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import GaitFile, gait_file_from_dict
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
        return len(protocol.encode_read(self.address, self.n))

    @property
    def bytes_in(self) -> int:
        """The awaited reply's bytes."""
        return len(protocol.encode_reply(self.address, bytes(self.n)))


IMU_READS: Tuple[SensorRead, ...] = (
    SensorRead("IMU_ROLL", registers.IMU_ROLL, registers.FLOAT_LEN),
    SensorRead("IMU_PITCH", registers.IMU_PITCH, registers.FLOAT_LEN),
)
SERVO_READ = SensorRead("MOTOR_ANGLE", registers.MOTOR_ANGLE, registers.N_MOTORS)


@dataclass(frozen=True)
class LoopLayout:
    """What an exported residual policy needs of the robot, checked against its metadata.

    Attributes:
        actions: the residual action its action layout describes.
        servo_readback: it observes the twelve servo angles.
        latency_ticks: how late (ticks) its observation was in training.
        period_s: its control period, s.
    """

    actions: residual.ResidualAction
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
    bounds = tuple(by_name.get(f"{first}_d{axis}_mm", 0.0) for axis in residual.AXES)
    return (bounds[0], bounds[1], bounds[2]), by_name.get(residual.PHASE_RATE_FIELD, 0.0)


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
    if not (0.0 <= rate < 1.0) or declared != residual.action_layout(residual_mm, rate):
        raise ArtifactError(
            f"the policy's action ({', '.join(f['name'] for f in fields)}) is not foot "
            "residuals the driver can add to the gait table",
            _REEXPORT,
        )
    actions = residual.ResidualAction(residual_mm, rate)
    observed = [(f["name"], float(f["scale"])) for f in meta["observation"]["fields"]]
    readable = {}
    for servo in (False, True):
        layout = residual_obs.observation_layout(actions.names, servo)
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


def check_trajectory_generator(
    policy: ActorPolicy, gait: GaitFile, gait_path: str, speed_mps: float
) -> None:
    """Refuse a gait file whose row at the commanded speed is not the one the policy was
    trained on.

    The residuals are corrections of one trajectory generator; on another they are noise.
    Deploy runs the row nearest ``speed_mps`` (:meth:`GaitFile.params_for_speed`), as the
    residual env did at that V_ref, so that row and the sample period must be the training
    table's; rows never sent (another speed's) may differ. A policy without a recorded
    trajectory generator makes no claim to check.

    Raises:
        ArtifactError: the row (or the sample period) differs, or the recorded table does
            not parse.
    """
    trained = policy.metadata.get("trajectory_generator")
    if not isinstance(trained, dict):
        return
    theirs = gait_file_from_dict(trained, "the policy's trajectory_generator")
    if theirs.sample_period_s == gait.sample_period_s and theirs.params_for_speed(
        speed_mps
    ) == gait.params_for_speed(speed_mps):
        return
    raise ArtifactError(
        f"{gait_path} is not the gait table the policy was trained on (its row at "
        f"{speed_mps:g} m/s differs from the metadata's trajectory_generator)",
        "deploy the policy with the gait file of its training config (env.gait_file)",
    )


def tick_link_budget(
    sample_frames: Sequence[bytes],
    period_s: float,
    reads: Sequence[SensorRead],
    baudrate: int = protocol.BAUDRATE,
) -> LinkBudget:
    """The line's load of one closed-loop tick: the sample's frames, then each read awaited.

    The reads are the tick's heartbeat (one LinkBudget "heartbeat read" per register
    read), so the line time is the replay's formula of
    :mod:`dogzilla_gait.deploy.wire.link_budget`.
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
    imu = np.array([bytemaps.decode_float(replies[0]), bytemaps.decode_float(replies[1])])
    servo = None
    if len(replies) > 2:
        angles = bytemaps.decode_motor_angles(replies[2])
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
        self.table = residual.trajectory_table(params)
        self.phase = 0.0
        self.prev_action = np.zeros(layout.actions.size, dtype=np.float32)
        self.last_residual_mm = np.zeros((len(LEGS), 3))
        packed = self._pack(first)
        # The wire delays one tick itself; the rest of the trained latency is added here.
        self._delay = residual_obs.WireDelay(layout.latency_ticks - 1, packed)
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
        return residual_obs.residual_observation(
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
        residual_mm, rate = self.layout.actions.split(action)
        phase = self.phase
        feet = residual.residual_feet(residual.table_feet(self.table, phase), residual_mm)
        self.phase = residual.advance_phase(phase, self.layout.period_s, self.params.period_s, rate)
        self.prev_action = np.minimum(np.maximum(action, -1.0), 1.0)
        self.last_residual_mm = residual_mm
        return TickResult(feet, residual_mm, rate, phase, obs, self.prev_action)

    def ramp_out(self, amplitude: float, stance_mm: np.ndarray) -> np.ndarray:
        """Feet of a ramp-out tick: the gait with the last residuals, scaled towards the
        stance by ``amplitude`` (1 the gait, 0 the stance); the phase runs at rate 0."""
        gait = residual.residual_feet(
            residual.table_feet(self.table, self.phase), self.last_residual_mm
        )
        self.phase = residual.advance_phase(
            self.phase, self.layout.period_s, self.params.period_s, 0.0
        )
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

    def first_frames(self, mode: int = protocol.MODE_WRITE, per_byte: bool = False) -> List[bytes]:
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

    The ramps are the replay's (:func:`~dogzilla_gait.deploy.replay.plan.plan_replay` at the
    policy's period), and the open-loop gait between them must pass
    :func:`~dogzilla_gait.deploy.replay.plan.require_safe`: a table the servos cannot follow is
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
