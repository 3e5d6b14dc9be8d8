"""The DOGZILLA S1's value <-> byte maps and the wire order of legs and motors.

Pure functions, no I/O; facts as in :mod:`~dogzilla_gait.deploy.wire.protocol`.

Byte maps (vendor ``conver2u8`` / ``conver2float``), reproduced exactly, including the
truncation of ``int()`` and the order of the floating-point operations:

- range ``[lo, hi]``: ``v >= hi -> 255``, ``v <= lo -> min_byte``, else
  ``int(255 / (hi - lo) * (v - lo))``; the vendor's way back is ``b / 255 * (hi - lo) + lo``,
  the lower edge of the byte's bin. In exact arithmetic that is an inverse, in floating
  point it is not: for about a third of the bytes ``conver2u8(conver2float(b)) == b - 1``
  (e.g. the calf's byte 2), so a value read back and written again creeps down;
- symmetric limit ``L``: ``v >= L -> 255``, ``v <= -L -> min_byte``, else
  ``int(128 + 128 * v / L)``. The vendor's way back, ``(b - 128) / 255 * L``, is not an
  inverse at all: it is half the scale.

Both kinds keep the vendor's way back as ``to_value_vendor`` and offer ``to_value``, the
inverse this project uses: the centre of the byte's bin (``hi`` for 255 on a range), so
that ``to_byte(to_value(b)) == b`` for every byte and ``|to_value(to_byte(v)) - v|`` is at
most half a step inside the limits.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Tuple, Union

import numpy as np

from dogzilla_gait.deploy.wire.registers import (
    FIRMWARE_LEN,
    FLOAT_LEN,
    MOTOR_ANGLE,
    N_LEGS,
    N_MOTORS,
)
from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM, LEGS, MOTOR_LIMIT_DEG


@dataclass(frozen=True)
class RangeScale:
    """Vendor ``conver2u8(v, [lo, hi])``: a value in ``[lo, hi]`` onto one byte.

    Attributes:
        lo: value mapped to ``min_byte`` (and everything below it).
        hi: value mapped to 255 (and everything above it).
        min_byte: 0, or 1 for the vendor's ``mode=1`` (mark time, periods: 0 means off).
    """

    lo: float
    hi: float
    min_byte: int = 0

    @property
    def step(self) -> float:
        """Value per byte step (the resolution)."""
        return (self.hi - self.lo) / 255.0

    def to_byte(self, value: float) -> int:
        """Vendor conversion, exactly (truncating ``int()``)."""
        if value >= self.hi:
            return 0xFF
        if value <= self.lo:
            return self.min_byte
        return int(255 / (self.hi - self.lo) * (value - self.lo))

    def to_value(self, byte: int) -> float:
        """The project's inverse: the centre of the byte's bin, ``hi`` for 255.

        ``to_byte(to_value(b)) == b`` for every byte ``b`` >= ``min_byte``.
        """
        if byte >= 0xFF:
            return self.hi
        return (byte + 0.5) / 255.0 * (self.hi - self.lo) + self.lo

    def to_value_vendor(self, byte: int) -> float:
        """Vendor ``conver2float(b, [lo, hi]) = b / 255 * (hi - lo) + lo`` (lower bin edge)."""
        return byte / 255.0 * (self.hi - self.lo) + self.lo

    def to_bytes(self, values: np.ndarray) -> np.ndarray:
        """:meth:`to_byte` over an array (same operations, so the same truncation)."""
        v = np.asarray(values, dtype=float)
        raw = np.trunc(255 / (self.hi - self.lo) * (v - self.lo))
        out = np.where(v >= self.hi, 255.0, np.where(v <= self.lo, float(self.min_byte), raw))
        return out.astype(np.uint8)

    def to_values(self, data: np.ndarray) -> np.ndarray:
        """:meth:`to_value` over an array."""
        b = np.asarray(data, dtype=float)
        centre = (b + 0.5) / 255.0 * (self.hi - self.lo) + self.lo
        return np.where(b >= 255, self.hi, centre)


@dataclass(frozen=True)
class SymmetricScale:
    """Vendor ``conver2u8(v, L)`` for a symmetric limit ``[-L, L]`` (128 is zero).

    Attributes:
        limit: L, the value mapped to 255.
        min_byte: 0, or 1 for the vendor's ``mode=1``.
    """

    limit: float
    min_byte: int = 0

    @property
    def step(self) -> float:
        """Value per byte step (the resolution), L / 128."""
        return self.limit / 128.0

    def to_byte(self, value: float) -> int:
        """Vendor conversion, exactly (truncating ``int()``)."""
        if value >= self.limit:
            return 0xFF
        if value <= -self.limit:
            return self.min_byte
        return int(128 + 128 * value / self.limit)

    def to_value(self, byte: int) -> float:
        """The project's inverse: the centre of the byte's bin, ``(b - 127.5) * L / 128``.

        For every ``v`` in ``(-L, L)``, ``|to_value(to_byte(v)) - v| <= step / 2`` and
        ``to_byte(to_value(b)) == b`` for every byte ``b``.
        """
        return (byte - 127.5) * self.limit / 128.0

    def to_value_vendor(self, byte: int) -> float:
        """Vendor ``conver2float(b, L) = (b - 128) / 255 * L``: not an inverse (half scale)."""
        return (byte - 128.0) / 255.0 * self.limit

    def to_bytes(self, values: np.ndarray) -> np.ndarray:
        """:meth:`to_byte` over an array (same operations, so the same truncation)."""
        v = np.asarray(values, dtype=float)
        raw = np.trunc(128 + 128 * v / self.limit)
        out = np.where(
            v >= self.limit, 255.0, np.where(v <= -self.limit, float(self.min_byte), raw)
        )
        return out.astype(np.uint8)

    def to_values(self, data: np.ndarray) -> np.ndarray:
        """:meth:`to_value` over an array."""
        return (np.asarray(data, dtype=float) - 127.5) * self.limit / 128.0


Scale = Union[RangeScale, SymmetricScale]


def _leg_scales() -> Tuple[Scale, Scale, Scale]:
    x_lo, x_hi = LEG_LIMIT_MM[0]
    y_lo, y_hi = LEG_LIMIT_MM[1]
    assert x_lo == -x_hi and y_lo == -y_hi, "the vendor's x and y leg limits are symmetric"
    return (
        SymmetricScale(float(x_hi)),
        SymmetricScale(float(y_hi)),
        RangeScale(float(LEG_LIMIT_MM[2, 0]), float(LEG_LIMIT_MM[2, 1])),
    )


# Vendor LEG_LIMIT [35, 18, [75, 115]] (mm, leg frame x, y, z).
LEG_SCALES: Tuple[Scale, Scale, Scale] = _leg_scales()
# Vendor MOTOR_LIMIT (deg, servo frame) in joint order (shoulder, thigh, calf) like
# kinematics.MOTOR_LIMIT_DEG; on the wire each leg is (calf, thigh, shoulder).
MOTOR_SCALES: Tuple[RangeScale, RangeScale, RangeScale] = tuple(  # type: ignore[assignment]
    RangeScale(float(lo), float(hi)) for lo, hi in MOTOR_LIMIT_DEG
)
# Body commands (vendor PARAM of DOGZILLALib 2.0.7; speeds in the vendor's units).
VX_SCALE = SymmetricScale(25.0)
VY_SCALE = SymmetricScale(18.0)
VYAW_SCALE = SymmetricScale(100.0)
TRANSLATION_SCALES: Tuple[Scale, Scale, Scale] = (
    SymmetricScale(35.0),
    SymmetricScale(18.0),
    RangeScale(75.0, 115.0),
)
ATTITUDE_SCALES: Tuple[SymmetricScale, SymmetricScale, SymmetricScale] = (
    SymmetricScale(20.0),
    SymmetricScale(15.0),
    SymmetricScale(11.0),
)
MARK_TIME_SCALE = RangeScale(10.0, 35.0, min_byte=1)  # 0 written separately means off
PERIOD_SCALE = RangeScale(1.5, 8.0, min_byte=1)  # periodic rotation/translation, s


def encode_float(value: float) -> bytes:
    """An IMU register's 4 bytes: float32, little-endian (vendor ``Byte2Float``)."""
    return struct.pack("<f", value)


def decode_float(data: bytes) -> float:
    """Inverse of :func:`encode_float` (reads the first 4 bytes)."""
    return float(struct.unpack("<f", bytes(data[:FLOAT_LEN]))[0])


def decode_firmware(data: bytes) -> str:
    """Firmware string as DOGZILLALib reads it: bytes 2..9, ASCII, NULs stripped.

    The meaning of the first two bytes is not documented; :meth:`Dogzilla.read` gives
    all ten.
    """
    return bytes(data[2:FIRMWARE_LEN]).decode("ascii", errors="replace").strip("\0 ")


# ---------------------------------------------------------------------------------------
# Wire order of legs and motors
# ---------------------------------------------------------------------------------------
def leg_slot(vendor_id: int) -> int:
    """Index of a vendor leg (1 LF, 2 RF, 3 RR, 4 LR) in the 12-byte LEG_POS/MOTOR blocks."""
    if vendor_id not in (1, 2, 3, 4):
        raise ValueError(f"vendor leg id must be 1-4, got {vendor_id!r}")
    return 3 * (vendor_id - 1)


def motor_address(motor_id: int) -> int:
    """Address of a vendor motor id (11..43): second digit 1 calf, 2 thigh, 3 shoulder."""
    leg, joint = divmod(int(motor_id), 10)
    if leg not in (1, 2, 3, 4) or joint not in (1, 2, 3):
        raise ValueError(f"motor id must be one of 11-13, 21-23, 31-33, 41-43, got {motor_id}")
    return MOTOR_ANGLE + leg_slot(leg) + joint - 1


def encode_leg_positions(feet_mm: np.ndarray) -> bytes:
    """Foot positions (mm, leg frame, ``(4, 3)`` in LEGS order) as the 12 LEG_POS bytes.

    No limit check here: values beyond LEG_LIMIT saturate as in the vendor library. The
    driver refuses them before they get here.
    """
    feet = np.asarray(feet_mm, dtype=float).reshape(N_LEGS, 3)
    out = np.zeros(N_MOTORS, dtype=np.uint8)
    for leg in LEGS:
        slot = leg_slot(leg.vendor_id)
        for axis in range(3):
            out[slot + axis] = LEG_SCALES[axis].to_byte(float(feet[leg.index, axis]))
    return out.tobytes()


def decode_leg_positions(data: bytes) -> np.ndarray:
    """12 LEG_POS bytes (wire order) to foot positions (mm, ``(4, 3)``, LEGS order).

    Each coordinate is the centre of its byte's bin: within half a step of what was
    encoded (x 0.14 mm, y 0.07 mm, z 0.08 mm).
    """
    raw = np.frombuffer(bytes(data[:N_MOTORS]), dtype=np.uint8)
    feet = np.zeros((N_LEGS, 3))
    for leg in LEGS:
        slot = leg_slot(leg.vendor_id)
        for axis in range(3):
            feet[leg.index, axis] = LEG_SCALES[axis].to_value(int(raw[slot + axis]))
    return feet


def encode_motor_angles(servo_deg: np.ndarray) -> bytes:
    """Servo angles (deg, ``(4, 3)``, LEGS order, joint order shoulder, thigh, calf) as
    the 12 MOTOR_ANGLE bytes (wire order: motors 11, 12, 13, 21, ...; calf first)."""
    angles = np.asarray(servo_deg, dtype=float).reshape(N_LEGS, 3)
    out = np.zeros(N_MOTORS, dtype=np.uint8)
    for leg in LEGS:
        slot = leg_slot(leg.vendor_id)
        for joint in range(3):  # shoulder, thigh, calf
            out[slot + 2 - joint] = MOTOR_SCALES[joint].to_byte(float(angles[leg.index, joint]))
    return out.tobytes()


def decode_motor_angles(data: bytes, vendor: bool = False) -> np.ndarray:
    """12 MOTOR_ANGLE bytes to servo angles (deg, ``(4, 3)``, LEGS order, joint order).

    Args:
        data: the bytes in wire order.
        vendor: decode as DOGZILLALib's ``read_motor`` does (lower bin edge) instead of
            the bin centre.
    """
    raw = np.frombuffer(bytes(data[:N_MOTORS]), dtype=np.uint8)
    angles = np.zeros((N_LEGS, 3))
    for leg in LEGS:
        slot = leg_slot(leg.vendor_id)
        for joint in range(3):
            scale = MOTOR_SCALES[joint]
            byte = int(raw[slot + 2 - joint])
            value = scale.to_value_vendor(byte) if vendor else scale.to_value(byte)
            angles[leg.index, joint] = value
    return angles
