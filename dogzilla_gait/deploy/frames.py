"""What goes on the wire, checked first: limit checks and frame builders (pure, no I/O).

Every foot position and servo angle is tested against LEG_LIMIT / MOTOR_LIMIT
(:mod:`dogzilla_gait.policies.kinematics`) before a frame is built; a violation raises
:class:`~dogzilla_gait.errors.SafetyError`, so nothing is sent. The messages are generated
from the limit constants, never typed in. The serial class on top is
:class:`dogzilla_gait.deploy.driver.Dogzilla`.
"""

from __future__ import annotations

from typing import List, Sequence

import numpy as np

from dogzilla_gait.deploy import protocol as P
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM, LEGS, MOTOR_LIMIT_DEG

LIMIT_TOL = 1e-6
JOINT_NAMES = ("shoulder", "thigh", "calf")
AXIS_NAMES = ("x", "y", "z")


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


def check_leg_positions(feet_mm: np.ndarray) -> np.ndarray:
    """Return ``feet_mm`` as a ``(4, 3)`` array or raise SafetyError (nothing sent)."""
    feet = np.asarray(feet_mm, dtype=float)
    if feet.shape != (P.N_LEGS, 3):
        raise SafetyError(f"foot positions must have shape (4, 3), got {feet.shape}", "")
    bad = leg_limit_violations(feet)
    if bad:
        raise SafetyError(
            "foot position outside LEG_LIMIT, nothing sent: " + "; ".join(bad),
            f"keep feet within {leg_limit_text()} (leg frame)",
        )
    return feet


def check_motor_angles(servo_deg: np.ndarray) -> np.ndarray:
    """Return ``servo_deg`` as a ``(4, 3)`` array or raise SafetyError (nothing sent)."""
    angles = np.asarray(servo_deg, dtype=float)
    if angles.shape != (P.N_LEGS, 3):
        raise SafetyError(f"servo angles must have shape (4, 3), got {angles.shape}", "")
    bad = motor_limit_violations(angles)
    if bad:
        raise SafetyError(
            "servo angle outside MOTOR_LIMIT, nothing sent: " + "; ".join(bad),
            f"keep {motor_limit_text()}",
        )
    return angles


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
    return P.MOTOR_SCALES[joint].to_byte(float(angle_deg))


# ---------------------------------------------------------------------------------------
# Frame builders: what each command puts on the wire
# ---------------------------------------------------------------------------------------
def _block_frames(address: int, block: bytes, mode: int, per_byte: bool) -> List[bytes]:
    if per_byte:  # the vendor library's way: one frame per byte
        return [P.encode_write(address + i, block[i : i + 1], mode) for i in range(len(block))]
    return [P.encode_write(address, block, mode)]


def leg_position_frames(
    feet_mm: np.ndarray, mode: int = P.MODE_WRITE, per_byte: bool = False
) -> List[bytes]:
    """Frames that set all four feet (mm, leg frame, LEGS order); limits checked first."""
    block = P.encode_leg_positions(check_leg_positions(feet_mm))
    return _block_frames(P.LEG_POS, block, mode, per_byte)


def single_leg_frames(
    leg_index: int, xyz_mm: Sequence[float], mode: int = P.MODE_WRITE
) -> List[bytes]:
    """One foot (LEGS index), vendor-style: three one-byte frames; limits checked first."""
    feet = np.tile([0.0, 0.0, 100.0], (P.N_LEGS, 1))
    feet[leg_index] = xyz_mm
    block = P.encode_leg_positions(check_leg_positions(feet))
    slot = P.leg_slot(LEGS[leg_index].vendor_id)
    return [
        P.encode_write(P.LEG_POS + slot + i, block[slot + i : slot + i + 1], mode) for i in range(3)
    ]


def motor_angle_frames(
    servo_deg: np.ndarray, mode: int = P.MODE_WRITE, per_byte: bool = False
) -> List[bytes]:
    """Frames that set all twelve servos (deg, LEGS order, joint order); limits checked."""
    block = P.encode_motor_angles(check_motor_angles(servo_deg))
    return _block_frames(P.MOTOR_ANGLE, block, mode, per_byte)


def body_speed_frames(
    vx: float = 0.0, vy: float = 0.0, vyaw: float = 0.0, mode: int = P.MODE_WRITE
) -> List[bytes]:
    """The firmware's own gait at these speeds (vendor units); limits checked first.

    Raises:
        SafetyError: a speed outside its scale's limit (nothing sent).
    """
    values = (("vx", vx, P.VX_SCALE), ("vy", vy, P.VY_SCALE), ("vyaw", vyaw, P.VYAW_SCALE))
    for name, value, scale in values:
        if not (np.isfinite(value) and abs(value) <= scale.limit):
            raise SafetyError(
                f"{name} = {value} is outside ±{scale.limit:g}, nothing sent",
                f"keep {name} within ±{scale.limit:g}",
            )
    return [
        P.encode_write(address, [scale.to_byte(value)], mode)
        for address, (_, value, scale) in zip((P.VX, P.VY, P.VYAW), values)
    ]


def stop_frames(mode: int = P.MODE_WRITE) -> List[bytes]:
    """Vendor ``stop()``: VX = VY = 128, mark time 0, VYAW = 128, one byte per frame."""
    return [
        P.encode_write(P.VX, [P.SPEED_ZERO], mode),
        P.encode_write(P.VY, [P.SPEED_ZERO], mode),
        P.encode_write(P.MARK_TIME, [0], mode),
        P.encode_write(P.VYAW, [P.SPEED_ZERO], mode),
    ]


def stand_frames(mode: int = P.MODE_WRITE) -> List[bytes]:
    """Return to the standing pose (0x5D = 1)."""
    return [P.encode_write(P.STAND, [1], mode)]
