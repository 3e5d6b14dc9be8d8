"""What goes on the wire, checked first: limit checks and frame builders (pure, no I/O).

Every foot position and servo angle is tested against LEG_LIMIT / MOTOR_LIMIT
(:mod:`dogzilla_gait.policies.kinematics`) before a frame is built; a violation raises
:class:`~dogzilla_gait.errors.SafetyError`, so nothing is sent. The messages are generated
from the limit constants, never typed in. The serial class on top is
:class:`dogzilla_gait.deploy.wire.driver.Dogzilla`.
"""

from __future__ import annotations

import math
from typing import Callable, List, Optional, Sequence, Tuple, Union

import numpy as np

from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    DEFAULT_STANCE_Z_MM,
    LEG_LIMIT_MM,
    LEGS,
    MOTOR_LIMIT_DEG,
    body_to_leg_frame,
    foot_positions,
    joint_angles_all,
    leg_frame_to_body,
    servo_to_joint,
)
from dogzilla_gait.policies.servo_speed import (
    SERVO_SPEED_RAD_S,
    SERVO_TIME_PER_60_DEG_S,
    joint_step_limit_rad,
    joint_steps,
)

LIMIT_TOL = 1e-6
JOINT_NAMES = ("shoulder", "thigh", "calf")
AXIS_NAMES = ("x", "y", "z")
DEFAULT_STANCE_MM = (0.0, 0.0, DEFAULT_STANCE_Z_MM)
# A foot read back farther than this from DEFAULT_STANCE_MM after the stand command means
# the robot is not standing as expected (lying, held, a leg blocked): the replay refuses.
# The vendor's reset pose itself stands the feet 9.4 mm behind and 1.4 mm below it.
STANCE_TOLERANCE_MM = 25.0
# Two reads of the servo angles whose feet differ by less than this: the servos have come
# to rest. One byte step of the thigh (0.62 deg) moves a standing foot about 1.2 mm.
SETTLED_MM = 1.5


# ---------------------------------------------------------------------------------------
# Limit checks: they run before any byte leaves
# ---------------------------------------------------------------------------------------
def _range_text(lo: float, hi: float) -> str:
    return f"±{hi:g}" if lo == -hi else f"{lo:g}-{hi:g}"


def leg_limit_text() -> str:
    """LEG_LIMIT in words, from :data:`LEG_LIMIT_MM`: ``"x ±35, y ±18, z 75-115 mm"``."""
    parts = [f"{axis} {_range_text(lo, hi)}" for axis, (lo, hi) in zip(AXIS_NAMES, LEG_LIMIT_MM)]
    return ", ".join(parts) + " mm"


def motor_limit_text() -> str:
    """MOTOR_LIMIT in words, from :data:`MOTOR_LIMIT_DEG`:
    ``"shoulder in [-31, 31], thigh in [-66, 93], calf in [-73, 57] deg"``."""
    parts = [
        f"{joint} in [{lo:g}, {hi:g}]" for joint, (lo, hi) in zip(JOINT_NAMES, MOTOR_LIMIT_DEG)
    ]
    return ", ".join(parts) + " deg"


def _limit_violations(
    values: np.ndarray, limits: np.ndarray, names: Sequence[str], unit: str, max_items: int
) -> List[str]:
    """Describe every entry of ``values`` (``(..., 4, 3)``) outside ``limits`` (3, 2)."""
    v = np.asarray(values, dtype=float)
    lo, hi = limits[:, 0], limits[:, 1]
    bad = ~np.isfinite(v) | (v < lo - LIMIT_TOL) | (v > hi + LIMIT_TOL)
    out: List[str] = []
    for index in np.argwhere(bad)[:max_items]:
        *sample, leg_i, k = (int(i) for i in index)
        where = f"sample {sample[0]} " if sample else ""
        out.append(
            f"{where}{LEGS[leg_i].name} {names[k]} = {v[tuple(index)]:.2f} {unit} "
            f"not in [{lo[k]:g}, {hi[k]:g}]"
        )
    extra = int(bad.sum()) - len(out)
    if extra > 0:
        out.append(f"and {extra} more")
    return out


def leg_limit_violations(feet_mm: np.ndarray, max_items: int = 5) -> List[str]:
    """Describe every foot position (mm, leg frame, ``(..., 4, 3)``) outside LEG_LIMIT."""
    return _limit_violations(feet_mm, LEG_LIMIT_MM, AXIS_NAMES, "mm", max_items)


def motor_limit_violations(servo_deg: np.ndarray, max_items: int = 5) -> List[str]:
    """Describe every servo angle (deg, ``(..., 4, 3)``, joint order) outside MOTOR_LIMIT."""
    return _limit_violations(servo_deg, MOTOR_LIMIT_DEG, JOINT_NAMES, "deg", max_items)


def _checked_block(
    values: np.ndarray,
    what: str,
    violations: Callable[[np.ndarray], List[str]],
    limit: str,
    fix: str,
) -> np.ndarray:
    """``values`` as a ``(4, 3)`` array, or SafetyError naming what breaks ``limit``."""
    block = np.asarray(values, dtype=float)
    if block.shape != (registers.N_LEGS, 3):
        raise SafetyError(f"{what}s must have shape (4, 3), got {block.shape}", "")
    bad = violations(block)
    if bad:
        raise SafetyError(f"{what} outside {limit}, nothing sent: " + "; ".join(bad), fix)
    return block


def check_leg_positions(feet_mm: np.ndarray) -> np.ndarray:
    """Return ``feet_mm`` as a ``(4, 3)`` array or raise SafetyError (nothing sent)."""
    fix = f"keep feet within {leg_limit_text()} (leg frame)"
    return _checked_block(feet_mm, "foot position", leg_limit_violations, "LEG_LIMIT", fix)


def check_motor_angles(servo_deg: np.ndarray) -> np.ndarray:
    """Return ``servo_deg`` as a ``(4, 3)`` array or raise SafetyError (nothing sent)."""
    fix = f"keep {motor_limit_text()}"
    return _checked_block(servo_deg, "servo angle", motor_limit_violations, "MOTOR_LIMIT", fix)


def check_motor_angle(motor_id: int, angle_deg: float) -> int:
    """The one byte of a single servo command (vendor id 11..43, deg), limits checked.

    Raises:
        SafetyError: the angle is outside MOTOR_LIMIT (nothing sent).
    """
    joint = 3 - motor_id % 10  # 1 calf -> 2, 2 thigh -> 1, 3 shoulder -> 0
    lo, hi = MOTOR_LIMIT_DEG[joint]
    if not (np.isfinite(angle_deg) and lo - LIMIT_TOL <= angle_deg <= hi + LIMIT_TOL):
        raise SafetyError(
            f"motor {motor_id} ({JOINT_NAMES[joint]}) angle {angle_deg} deg not in "
            f"[{lo:g}, {hi:g}], nothing sent",
            f"keep {motor_limit_text()}",
        )
    return bytemaps.MOTOR_SCALES[joint].to_byte(float(angle_deg))


# ---------------------------------------------------------------------------------------
# Frame builders: what each command puts on the wire
# ---------------------------------------------------------------------------------------
def _block_frames(address: int, block: bytes, mode: int, per_byte: bool) -> List[bytes]:
    if per_byte:  # the vendor library's way: one frame per byte
        return [
            protocol.encode_write(address + i, block[i : i + 1], mode) for i in range(len(block))
        ]
    return [protocol.encode_write(address, block, mode)]


def leg_position_frames(
    feet_mm: np.ndarray, mode: int = protocol.MODE_WRITE, per_byte: bool = False
) -> List[bytes]:
    """Frames that set all four feet (mm, leg frame, LEGS order); limits checked first."""
    return _block_frames(
        registers.LEG_POS,
        bytemaps.encode_leg_positions(check_leg_positions(feet_mm)),
        mode,
        per_byte,
    )


def single_leg_frames(
    leg_index: int, xyz_mm: Sequence[float], mode: int = protocol.MODE_WRITE
) -> List[bytes]:
    """One foot (LEGS index), vendor-style: three one-byte frames; limits checked first."""
    feet = np.tile([0.0, 0.0, 100.0], (registers.N_LEGS, 1))
    feet[leg_index] = xyz_mm
    block = bytemaps.encode_leg_positions(check_leg_positions(feet))
    slot = bytemaps.leg_slot(LEGS[leg_index].vendor_id)
    return _block_frames(registers.LEG_POS + slot, block[slot : slot + 3], mode, per_byte=True)


def motor_angle_frames(
    servo_deg: np.ndarray, mode: int = protocol.MODE_WRITE, per_byte: bool = False
) -> List[bytes]:
    """Frames that set all twelve servos (deg, LEGS order, joint order); limits checked."""
    return _block_frames(
        registers.MOTOR_ANGLE,
        bytemaps.encode_motor_angles(check_motor_angles(servo_deg)),
        mode,
        per_byte,
    )


def body_speed_frames(
    vx: float = 0.0, vy: float = 0.0, vyaw: float = 0.0, mode: int = protocol.MODE_WRITE
) -> List[bytes]:
    """The firmware's own gait at these speeds (vendor units); limits checked first.

    Raises:
        SafetyError: a speed outside its scale's limit (nothing sent).
    """
    values = (
        ("vx", vx, bytemaps.VX_SCALE),
        ("vy", vy, bytemaps.VY_SCALE),
        ("vyaw", vyaw, bytemaps.VYAW_SCALE),
    )
    for name, value, scale in values:
        if not (np.isfinite(value) and abs(value) <= scale.limit):
            raise SafetyError(
                f"{name} = {value} is outside ±{scale.limit:g}, nothing sent",
                f"keep {name} within ±{scale.limit:g}",
            )
    return [
        protocol.encode_write(address, [scale.to_byte(value)], mode)
        for address, (_, value, scale) in zip((registers.VX, registers.VY, registers.VYAW), values)
    ]


def stop_frames(mode: int = protocol.MODE_WRITE) -> List[bytes]:
    """Vendor ``stop()``: VX = VY = 128, mark time 0, VYAW = 128, one byte per frame."""
    return [
        protocol.encode_write(registers.VX, [registers.SPEED_ZERO], mode),
        protocol.encode_write(registers.VY, [registers.SPEED_ZERO], mode),
        protocol.encode_write(registers.MARK_TIME, [0], mode),
        protocol.encode_write(registers.VYAW, [registers.SPEED_ZERO], mode),
    ]


def stand_frames(mode: int = protocol.MODE_WRITE) -> List[bytes]:
    """Return to the standing pose (0x5D = 1)."""
    return [protocol.encode_write(registers.STAND, [1], mode)]


# ---------------------------------------------------------------------------------------
# What the robot reports back: did it stop, does it stand
# ---------------------------------------------------------------------------------------
def feet_of_servo_deg(
    servo_deg: np.ndarray, calibration: Optional[Calibration] = None
) -> np.ndarray:
    """The feet (leg frame, mm, ``(..., 4, 3)``) of servo angles read back (deg).

    Forward kinematics (thesis eq. 11) through ``calibration``'s servo zero and geometry
    (default the assumed ones of :func:`~dogzilla_gait.policies.kinematics.servo_to_joint`).
    """
    g = calibration.geometry if calibration is not None else DEFAULT_GEOMETRY
    q = servo_to_joint(np.asarray(servo_deg, dtype=float), calibration)
    return body_to_leg_frame(foot_positions(q, g), None, g)


def speeds_stopped(speed_bytes: bytes, mark_time: int) -> bool:
    """Whether VX, VY, VYAW (0x30-0x32, read as one block) are 128 and mark time is off."""
    return (
        len(speed_bytes) >= 3
        and all(b == registers.SPEED_ZERO for b in speed_bytes[:3])
        and (mark_time == 0)
    )


def stand_settled(
    before_deg: np.ndarray,
    after_deg: np.ndarray,
    tolerance_mm: float = STANCE_TOLERANCE_MM,
    calibration: Optional[Calibration] = None,
) -> Tuple[bool, float]:
    """Whether two successive servo reads show a robot at rest near the stance.

    Returns:
        ``(settled, offset_mm)``: every foot moved less than :data:`SETTLED_MM` between the
        reads and lies within ``tolerance_mm`` of :data:`DEFAULT_STANCE_MM`; the largest
        distance of a foot from that stance, mm.
    """
    before = feet_of_servo_deg(before_deg, calibration)
    after = feet_of_servo_deg(after_deg, calibration)
    moved = float(np.linalg.norm(after - before, axis=-1).max())
    offset = float(np.linalg.norm(after - np.asarray(DEFAULT_STANCE_MM), axis=-1).max())
    return moved < SETTLED_MM and offset <= tolerance_mm, offset


# ---------------------------------------------------------------------------------------
# Continuity: a stream of targets the servos can follow
# ---------------------------------------------------------------------------------------
def joints_of_feet_mm(feet_mm: np.ndarray, calibration: Optional[Calibration] = None) -> np.ndarray:
    """Joint angles (rad, ``(..., 4, 3)``) of foot targets (leg frame, mm) for
    ``calibration``'s geometry; NaN where a target is out of reach (closed-form IK,
    thesis eq. 12)."""
    g = calibration.geometry if calibration is not None else DEFAULT_GEOMETRY
    q, reachable = joint_angles_all(
        leg_frame_to_body(np.asarray(feet_mm, dtype=float), None, g), geometry=g, return_mask=True
    )
    return np.where(np.asarray(reachable)[..., None], q, np.nan)


def sent_targets(
    frames: Sequence[Sequence[bytes]], calibration: Optional[Calibration] = None
) -> Tuple[np.ndarray, np.ndarray]:
    """What the robot receives: joints (rad) and feet (mm), ``(N, 4, 3)`` each, decoded
    from the bytes of each sample's frames (a LEG_POS or MOTOR_ANGLE block, in one frame or
    one byte per frame, as the builders above make them), all samples at once."""
    if not frames:
        return np.zeros((0, registers.N_LEGS, 3)), np.zeros((0, registers.N_LEGS, 3))
    # DATA sits between the 5 header bytes (55 00 LEN MODE ADDR) and CHK 00 AA.
    raw = b"".join(frame[5:-3] for sample in frames for frame in sample)
    blocks = (
        np.frombuffer(raw, dtype=np.uint8).reshape(len(frames), registers.N_MOTORS).astype(float)
    )
    slots = np.array([bytemaps.leg_slot(leg.vendor_id) for leg in LEGS])
    if frames[0][0][4] == registers.MOTOR_ANGLE:  # wire order per leg: calf, thigh, shoulder
        servo = np.stack(
            [bytemaps.MOTOR_SCALES[j].to_values(blocks[:, slots + 2 - j]) for j in range(3)],
            axis=-1,
        )
        return servo_to_joint(servo, calibration), feet_of_servo_deg(servo, calibration)
    feet = np.stack(
        [bytemaps.LEG_SCALES[a].to_values(blocks[:, slots + a]) for a in range(3)], axis=-1
    )
    return joints_of_feet_mm(feet, calibration), feet


def continuity_violations(
    joints_rad: np.ndarray,
    feet_mm: np.ndarray,
    interval_s: Union[np.ndarray, float],
    speed_rad_s: float = SERVO_SPEED_RAD_S,
    max_items: int = 5,
    first_sample: int = 0,
) -> List[str]:
    """Describe every step between consecutive targets that the servos cannot follow.

    Derivation. A joint covers at most ``omega * dt`` between two targets sent ``dt``
    apart (:mod:`dogzilla_gait.policies.servo_speed`, the limit the search obeys too:
    20.4 deg at the thesis' 34 ms, 12.0 deg at 20 ms). Each foot is placed by its three
    joints; the foot reaches the next target within one interval if and only if every
    joint does, i.e. if ``|q_i[k+1] - q_i[k]| <= omega * dt`` for the joint angles of
    both targets (from the closed-form inverse kinematics of thesis eq. 12; no
    linearisation, so no Jacobian is needed: the foot's move ``dp ~ J(q) dq`` is bounded
    exactly where every ``dq_i`` is). The check is therefore made on joint angles, and
    the message also gives the foot's move in mm. It ignores acceleration (the servo is
    taken at full speed at once), so it is
    necessary, not sufficient: a stream it refuses cannot be followed.

    Args:
        joints_rad: ``(N, 4, 3)`` joint angles of consecutive targets, rad.
        feet_mm: ``(N, 4, 3)`` the same targets as feet (leg frame, mm), for the message.
        interval_s: time between consecutive targets, s (a scalar or ``(N - 1,)``).
        speed_rad_s: servo speed, rad/s.
        max_items: at most this many descriptions (and "and N more").
        first_sample: index of the first target, for the message.
    """
    q = np.asarray(joints_rad, dtype=float)
    if q.shape[0] < 2:
        return []
    dt = np.broadcast_to(np.asarray(interval_s, dtype=float), (q.shape[0] - 1,))
    allowed = joint_step_limit_rad(dt, speed_rad_s)[:, None, None]
    step = joint_steps(q)
    bad = ~np.isfinite(step) | (step > allowed + 1e-9)
    moves = np.linalg.norm(np.diff(np.asarray(feet_mm, dtype=float), axis=0), axis=-1)
    out: List[str] = []
    for k, leg_i, joint in np.argwhere(bad)[:max_items]:
        k, leg_i, joint = int(k), int(leg_i), int(joint)
        out.append(
            f"sample {first_sample + k} -> {first_sample + k + 1}: {LEGS[leg_i].name} foot moves "
            f"{moves[k, leg_i]:.1f} mm, its {JOINT_NAMES[joint]} would turn "
            f"{math.degrees(step[k, leg_i, joint]):.1f} deg in {1000 * dt[k]:.0f} ms; the servo "
            f"follows at most {math.degrees(allowed[k, 0, 0]):.1f} deg "
            f"({SERVO_TIME_PER_60_DEG_S:g} s/60 deg)"
        )
    extra = int(bad.sum()) - len(out)
    if extra > 0:
        out.append(f"and {extra} more")
    return out
