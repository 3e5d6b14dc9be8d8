"""``dogzilla-gait calibrate --stand | --floor``: servo commands and their read-backs.

The servos' dynamics (gain, damping, friction, inertia, latency, deadband, speed limit)
show in how the twelve angles the robot reports follow the angles it is sent. The session,
robot side (Python 3.8, numpy + pyserial, the deploy driver):

1. :func:`plan_servos` lays the excitation around the stand pose in servo angles (deg),
   one row every ``command_period_s``: segments of steps (each amplitude up and back,
   both directions), sines at several frequencies and a chirp (at the middle
   amplitude), each segment starting and ending with a hold at the stand pose. Diagonal
   legs move in opposite directions, so every segment drives every selected joint both
   ways. Amplitudes are capped per mode
   (:data:`MODE_CAP_RAD`: lifted legs swing freely, loaded legs carry the robot) and by
   the room MOTOR_LIMIT leaves around the stand pose; every row is checked against
   MOTOR_LIMIT (with :data:`LIMIT_MARGIN_DEG` to spare) before the port is opened;
2. the user confirms the mode (a prompt, or ``--yes``);
3. :func:`run_servos`: stand, check the stand pose read back, ramp into the plan's stand
   pose and hold it :data:`~dogzilla_gait.deploy.log_schemas.SERVO_SETTLE_S`, then send
   the rows on an absolute schedule (MOTOR_ANGLE writes, 0x50-0x5B) and read the twelve
   angles back between them as fast as the link allows; ramp back out at the end. The
   driver sends stop and stand on every way out (error, Ctrl-C, SIGTERM).

The log (JSON lines, :data:`~dogzilla_gait.deploy.log_schemas.SERVO_LOG`): a ``header``
(mode, how it was confirmed, the plan and its segments, the motor-speed register 0x5C
this session wrote, firmware, battery, limits), one ``cmd`` record per write (segment,
servo angles as the wire carries them, raw bytes, monotonic send time), one ``read``
record per read-back (segment, raw bytes, monotonic request and reply times), and an
``end`` record. Written to a ``.part`` file renamed when the session completes.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import IO, Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.log_schemas import SERVO_MODES, SERVO_SETTLE_S
from dogzilla_gait.deploy.wire import bytemaps, registers
from dogzilla_gait.errors import ParameterError, SafetyError
from dogzilla_gait.policies.kinematics import JOINT_NAMES, LEG_NAMES, MOTOR_LIMIT_DEG

# Largest excursion from the stand pose, rad: free legs may swing far; legs that carry
# the robot move little, or it walks off or falls.
MODE_CAP_RAD = {"stand": 0.4, "floor": 0.1}
DEFAULT_AMPLITUDES_RAD = {"stand": (0.1, 0.2, 0.4), "floor": (0.03, 0.06, 0.1)}
DEFAULT_FREQUENCIES_HZ = (0.5, 1.0, 2.0, 4.0)
DEFAULT_CHIRP_S = 4.0
CHIRP_HZ = (0.5, 4.0)
DEFAULT_COMMAND_PERIOD_S = 0.02
DEFAULT_HOLD_S = 0.3  # at the stand pose, before and after every segment
DEFAULT_STEP_HOLD_S = 0.5  # on each side of a step
SINE_CYCLES = 2.0  # per frequency, at least SINE_MIN_S
SINE_MIN_S = 1.0
LIMIT_MARGIN_DEG = 2.0  # no row closer than this to a MOTOR_LIMIT end
RAMP_SPEED_DEG_S = 60.0  # ramp in and out, into the plan's stand pose and back
MAX_STAND_ERROR_DEG = 8.0  # the firmware's stand read back this far from the plan: refuse
MOTOR_SPEED = 255  # written to 0x5C before the session, so the log knows the value in force
# Diagonal pairs opposite: FL and RR one way, FR and RL the other (LEGS order).
LEG_DIRECTION = np.array([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Segment:
    """One excitation: a stretch of rows that starts and ends at the stand pose.

    Attributes:
        kind: ``"step"``, ``"sine"`` or ``"chirp"``.
        amplitude_rad: largest excursion asked for (before the room cap), rad.
        frequency_hz: sine frequency (0 for steps; the chirp's start).
        start: first row index; stop: one past the last.
    """

    kind: str
    amplitude_rad: float
    frequency_hz: float
    start: int
    stop: int

    def describe(self, period_s: float) -> Dict[str, Any]:
        """Plain values for the log header."""
        return {
            "kind": self.kind,
            "amplitude_rad": self.amplitude_rad,
            "frequency_hz": self.frequency_hz,
            "start_s": round(self.start * period_s, 6),
            "duration_s": round((self.stop - self.start) * period_s, 6),
        }


@dataclass(frozen=True)
class ServoPlan:
    """Everything a servo calibration sends, computed before the port is opened.

    Attributes:
        mode: ``"stand"`` (lifted) or ``"floor"`` (standing, loaded).
        joints: the joint kinds excited (the others hold the stand pose).
        stand_deg: ``(3,)`` stand pose, servo deg, joint order (all legs).
        servo_deg: ``(n, 4, 3)`` rows to send, servo deg, LEGS and joint order.
        segment: ``(n,)`` segment index of every row.
        segments: the segments, in order.
        command_period_s: time between rows, s.
        room_rad: ``(3,)`` the amplitude cap of each joint kind (mode cap and MOTOR_LIMIT).
    """

    mode: str
    joints: Tuple[str, ...]
    stand_deg: np.ndarray
    servo_deg: np.ndarray
    segment: np.ndarray
    segments: Tuple[Segment, ...]
    command_period_s: float
    room_rad: np.ndarray

    @property
    def n_rows(self) -> int:
        """Motor-angle writes of the excitation (ramps not counted)."""
        return int(self.servo_deg.shape[0])

    @property
    def duration_s(self) -> float:
        """Duration of the excitation, s (the ramps in and out and the SERVO_SETTLE_S hold add
        about 1.5 s)."""
        return self.n_rows * self.command_period_s

    def describe(self) -> Dict[str, Any]:
        """The plan's settings for the log header."""
        return {
            "mode": self.mode,
            "joints": list(self.joints),
            "stand_deg": self.stand_deg.tolist(),
            "rows": self.n_rows,
            "command_period_s": self.command_period_s,
            "duration_s": round(self.duration_s, 6),
            "room_rad": np.round(self.room_rad, 6).tolist(),
            "leg_direction": LEG_DIRECTION.tolist(),
            "segments": [s.describe(self.command_period_s) for s in self.segments],
        }


def _patterns(
    amplitudes_rad: Sequence[float],
    frequencies_hz: Sequence[float],
    chirp_s: float,
    period_s: float,
    hold_s: float,
    step_hold_s: float,
) -> List[Tuple[str, float, float, np.ndarray]]:
    """Unit-free excitation patterns (rad, excursion from the stand pose) with holds."""
    hold = np.zeros(max(1, int(round(hold_s / period_s))))

    def framed(body: np.ndarray) -> np.ndarray:
        return np.concatenate([hold, body, hold])

    side = np.ones(max(1, int(round(step_hold_s / period_s))))
    out = []
    for a in amplitudes_rad:
        for direction in (1.0, -1.0):  # up and back, then down and back
            out.append(("step", a, 0.0, framed(np.concatenate([direction * a * side, 0 * side]))))
    # Sines and the chirp at the middle amplitude: large enough to move every joint well
    # past its deadband, small enough that the servo does not spend it all torque-limited.
    big = sorted(amplitudes_rad)[len(amplitudes_rad) // 2]
    for f in frequencies_hz:
        t = np.arange(int(round(max(SINE_CYCLES / f, SINE_MIN_S) / period_s))) * period_s
        out.append(("sine", big, f, framed(big * np.sin(2 * np.pi * f * t))))
    if chirp_s > 0:
        t = np.arange(int(round(chirp_s / period_s))) * period_s
        f0, f1 = CHIRP_HZ
        phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / chirp_s * t**2)  # linear chirp
        out.append(("chirp", big, f0, framed(big * np.sin(phase))))
    return out


def check_ranges(checks: Sequence[Tuple[str, float, float, float, str]]) -> None:
    """Each ``(name, value, low, high, unit)`` of a session plan inside [low, high].

    Raises:
        ParameterError: the first value that is not (or is not a finite number).
    """
    for name, value, lo, hi, unit in checks:
        if not (np.isfinite(value) and lo <= value <= hi):
            raise ParameterError(
                f"{name} {value} {unit} is not in [{lo:g}, {hi:g}]", f"give a {name} in {unit}"
            )


def plan_servos(
    mode: str,
    stand_deg: Any,
    joints: Sequence[str] = JOINT_NAMES,
    amplitudes_rad: Optional[Sequence[float]] = None,
    frequencies_hz: Sequence[float] = DEFAULT_FREQUENCIES_HZ,
    chirp_s: float = DEFAULT_CHIRP_S,
    command_period_s: float = DEFAULT_COMMAND_PERIOD_S,
    hold_s: float = DEFAULT_HOLD_S,
    step_hold_s: float = DEFAULT_STEP_HOLD_S,
) -> ServoPlan:
    """The rows of a servo calibration (see the module docstring).

    Raises:
        ParameterError: an unknown mode or joint, an amplitude above the mode's cap, a bad
            frequency or period.
        SafetyError: a row within LIMIT_MARGIN_DEG of MOTOR_LIMIT (nothing was sent).
    """
    amps = _check_servo_request(
        mode, joints, amplitudes_rad, frequencies_hz, chirp_s, command_period_s, hold_s, step_hold_s
    )
    stand = np.asarray(stand_deg, dtype=float).reshape(3)
    room_rad = _room_rad(stand, MODE_CAP_RAD[mode])
    patterns = _patterns(amps, frequencies_hz, chirp_s, command_period_s, hold_s, step_hold_s)
    servo, seg_ids, segments = _servo_rows(patterns, stand, room_rad, joints)
    _check_servo_margin(servo)
    return ServoPlan(
        mode,
        tuple(j for j in JOINT_NAMES if j in joints),
        stand,
        servo,
        seg_ids,
        segments,
        float(command_period_s),
        room_rad,
    )


def _check_servo_request(
    mode: str,
    joints: Sequence[str],
    amplitudes_rad: Optional[Sequence[float]],
    frequencies_hz: Sequence[float],
    chirp_s: float,
    command_period_s: float,
    hold_s: float,
    step_hold_s: float,
) -> Tuple[float, ...]:
    """Refuse an unknown mode or joint and amplitudes, frequencies or times out of range."""
    if mode not in SERVO_MODES:
        raise ParameterError(f"unknown mode {mode!r}", "pass --stand (lifted) or --floor")
    unknown = [j for j in joints if j not in JOINT_NAMES]
    if unknown or not joints:
        raise ParameterError(
            f"unknown joint {unknown[0] if unknown else '(none)'!r}",
            f"choose among {' '.join(JOINT_NAMES)}",
        )
    cap = MODE_CAP_RAD[mode]
    amps = tuple(DEFAULT_AMPLITUDES_RAD[mode] if amplitudes_rad is None else amplitudes_rad)
    if not amps or any(not (np.isfinite(a) and 0.0 < a <= cap + 1e-12) for a in amps):
        raise ParameterError(
            f"amplitudes {amps} rad are not all in (0, {cap:g}] (the --{mode} cap)",
            f"give amplitudes up to {cap:g} rad",
        )
    if any(not (np.isfinite(f) and 0.05 <= f <= 10.0) for f in frequencies_hz):
        raise ParameterError(
            f"frequencies {tuple(frequencies_hz)} not in [0.05, 10] Hz", "e.g. 1 2"
        )
    check_ranges(
        (
            ("command period", command_period_s, 0.005, 0.2, "s"),
            ("chirp", chirp_s, 0.0, 60.0, "s"),
            ("hold", hold_s, 0.0, 5.0, "s"),
            ("step hold", step_hold_s, 0.05, 5.0, "s"),
        )
    )
    return amps


def _room_rad(stand: np.ndarray, cap: float) -> np.ndarray:
    """Each joint kind's room from the stand pose to MOTOR_LIMIT less the margin, rad."""
    room_deg = np.minimum(stand - MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1] - stand)
    room_rad = np.minimum(np.radians(room_deg - LIMIT_MARGIN_DEG), cap)
    if np.any(room_rad <= 0):
        raise SafetyError(
            f"the stand pose {stand.tolist()} deg leaves no room inside MOTOR_LIMIT, nothing sent",
            "stand the robot (or give the calibration of its servo zero)",
        )
    return room_rad


def _servo_rows(
    patterns: Any, stand: np.ndarray, room_rad: np.ndarray, joints: Sequence[str]
) -> Tuple[np.ndarray, np.ndarray, Tuple[Segment, ...]]:
    """The servo rows of every pattern, their segment ids and the segments."""
    mask = np.array([j in joints for j in JOINT_NAMES], dtype=float)
    rows, seg_ids, segments = [], [], []
    start = 0
    for index, (kind, amp, freq, pattern) in enumerate(patterns):
        # Excursion per joint kind: the pattern, scaled down where the room is smaller.
        excursion_rad = pattern[:, None] * np.minimum(1.0, room_rad / max(amp, 1e-12))[None, :]
        excursion_rad = np.clip(excursion_rad, -room_rad, room_rad) * mask
        deg = stand + np.degrees(LEG_DIRECTION[None, :, None] * excursion_rad[:, None, :])
        rows.append(deg)
        seg_ids.append(np.full(len(deg), index))
        segments.append(Segment(kind, float(amp), float(freq), start, start + len(deg)))
        start += len(deg)
    return np.concatenate(rows), np.concatenate(seg_ids), tuple(segments)


def _check_servo_margin(servo: np.ndarray) -> None:
    """Refuse a plan that comes within LIMIT_MARGIN_DEG of MOTOR_LIMIT (nothing sent)."""
    from dogzilla_gait.deploy.wire.frames import motor_limit_violations

    problems = motor_limit_violations(servo)
    low_deg, high_deg = MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1]
    close = (servo < low_deg + LIMIT_MARGIN_DEG - 1e-9) | (
        servo > high_deg - LIMIT_MARGIN_DEG + 1e-9
    )
    if problems or np.any(close):
        raise SafetyError(
            "the servo plan comes within "
            f"{LIMIT_MARGIN_DEG:g} deg of MOTOR_LIMIT, nothing was sent"
            + (f": {'; '.join(problems)}" if problems else ""),
            "lower the amplitudes",
        )


def ramp_deg(start: np.ndarray, end: np.ndarray, period_s: float) -> np.ndarray:
    """Rows from ``start`` (excluded) to ``end`` (included) at RAMP_SPEED_DEG_S at most."""
    distance = float(np.abs(np.asarray(end) - np.asarray(start)).max())
    n = max(1, int(np.ceil(distance / (RAMP_SPEED_DEG_S * period_s) - 1e-9)))
    u = np.arange(1, n + 1)[:, None, None] / n
    return start + u * (end - start)


# ---------------------------------------------------------------------------------------
# Running the session
# ---------------------------------------------------------------------------------------
def _read_record(dog: Any, segment: int, clock: Callable[[], float]) -> Dict[str, Any]:
    t_request = clock()
    data = bytes(dog.read(registers.MOTOR_ANGLE, registers.N_MOTORS)[: registers.N_MOTORS])
    return {
        "type": "read",
        "seg": segment,
        "bytes": data.hex(),
        "request_t_s": t_request,
        "reply_t_s": clock(),
    }


def _send_rows(
    dog: Any,
    rows: np.ndarray,
    segments: np.ndarray,
    period_s: float,
    log: IO[str],
    clock: Callable[[], float],
) -> int:
    """Send the rows on an absolute schedule, reading back between them; returns reads."""
    t0 = clock()
    reads = 0
    for k, (row, seg) in enumerate(zip(rows, segments.tolist())):
        pause_s = t0 + k * period_s - clock()
        if pause_s > 0:
            time.sleep(pause_s)
        wire = bytemaps.encode_motor_angles(row)
        sent = dog.write_motor_angles(row)
        log.write(
            json.dumps(
                {
                    "type": "cmd",
                    "seg": seg,
                    "servo_deg": np.round(bytemaps.decode_motor_angles(wire), 6).tolist(),
                    "bytes": wire.hex(),
                    "t_s": sent,
                }
            )
            + "\n"
        )
        # Read back until the next row is due (at least once: a late row still reads).
        due = t0 + (k + 1) * period_s
        while True:
            log.write(json.dumps(_read_record(dog, seg, clock)) + "\n")
            reads += 1
            if clock() >= due - 0.002:  # a read takes about 2 ms on the robot's link
                break
    return reads


def run_servos(
    dog: Any,
    plan: ServoPlan,
    log: IO[str],
    header: Dict[str, Any],
    clock: Callable[[], float] = time.monotonic,
    on_segment: Optional[Callable[[int], None]] = None,
) -> Dict[str, Any]:
    """Run the plan on an open driver and log every command and read-back.

    The caller holds the driver as a context manager, which sends stop and stand on
    every way out; this function ramps back to the firmware's stand pose when it
    completes.

    Raises:
        SafetyError: the stand pose read back is far from the plan's (wrong robot or
            calibration): the excitation would start somewhere unchecked.
    """
    t_start = clock()
    dog.set_motor_speed(MOTOR_SPEED)
    head = dict(
        header,
        firmware=dog.read_firmware(),
        battery_pct=dog.read_battery(),
        motor_speed=MOTOR_SPEED,
        start_t_s=t_start,
    )
    log.write(json.dumps(head) + "\n")
    dog.stand()
    time.sleep(0.5)  # the stand command is not instantaneous on the robot
    stood = dog.read_motor_angles()
    error = float(np.abs(stood - plan.stand_deg).max())
    if error > MAX_STAND_ERROR_DEG:
        raise SafetyError(
            f"the robot stands {error:.1f} deg away from the plan's stand pose, nothing moved",
            "give the robot's calibration (--calibration), or check that it stands",
        )
    target = np.tile(plan.stand_deg, (len(LEG_NAMES), 1))
    ramp = ramp_deg(stood, target, plan.command_period_s)
    settle = np.repeat(
        target[None], max(1, int(round(SERVO_SETTLE_S / plan.command_period_s))), axis=0
    )
    _send_rows(dog, np.concatenate([ramp, settle]), np.full(len(ramp) + len(settle), -1),
               plan.command_period_s, log, clock)  # fmt: skip
    reads = 0
    for index, segment in enumerate(plan.segments):
        sl = slice(segment.start, segment.stop)
        reads += _send_rows(
            dog, plan.servo_deg[sl], plan.segment[sl], plan.command_period_s, log, clock
        )
        if on_segment is not None:
            on_segment(index)
    back = ramp_deg(plan.servo_deg[-1], stood, plan.command_period_s)
    _send_rows(dog, back, np.full(len(back), -1), plan.command_period_s, log, clock)
    end = {
        "type": "end",
        "completed": True,
        "segments": len(plan.segments),
        "reads": reads,
        "battery_pct": dog.read_battery(),
        "duration_s": clock() - t_start,
    }
    log.write(json.dumps(end) + "\n")
    return end
