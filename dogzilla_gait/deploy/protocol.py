"""The DOGZILLA S1 serial protocol: frames, the memory table and the value <-> byte maps.

Pure functions and one incremental parser; no I/O. Facts from the vendor's protocol document
and its Python library (DOGZILLALib 2.0.7), collected in ``shared/reference/dogzilla-s1.md``.

Frame layout (every direction)::

    0x55 0x00 LEN MODE ADDR DATA... CHK 0x00 0xAA

- ``LEN`` is the length of the whole frame, ``len(DATA) + 8``;
- ``CHK = 255 - ((LEN + MODE + ADDR + sum(DATA)) mod 256)``;
- ``MODE`` is 0x01 for a write in DOGZILLALib (no reply). The vendor's protocol PDF and the
  XGO library write with 0x00 instead; both are accepted by :class:`FrameParser`, and
  :func:`encode_write` takes the mode as a parameter (default :data:`MODE_WRITE`);
- a read request is a frame of MODE 0x02 whose one data byte is the number of bytes wanted;
  the reply has MODE 0x12 and carries the data. Replies are parsed by their LEN, never by
  the number asked for (one project saw a 12-byte read answered with 15 data bytes).

A write of several bytes covers consecutive addresses from ``ADDR``. The four 4-byte IMU
registers (0x62-0x64) are the exception: each address is one float32 read on its own.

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
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np

from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM, LEGS, MOTOR_LIMIT_DEG

# ---------------------------------------------------------------------------------------
# Frame constants
# ---------------------------------------------------------------------------------------
HEADER = b"\x55\x00"
TAIL = b"\x00\xaa"
FRAME_OVERHEAD = 8  # header 2 + LEN + MODE + ADDR + CHK + tail 2
MAX_FRAME_LEN = 0xFF  # LEN is one byte
MAX_DATA = MAX_FRAME_LEN - FRAME_OVERHEAD

BAUDRATE = 115200  # the S1's UART
BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit
MIN_COMMAND_GAP_S = 0.001  # "at least 1 ms between commands" (XGO protocol page)

MODE_WRITE = 0x01  # DOGZILLALib's write mode (the project's default)
MODE_WRITE_PDF = 0x00  # the vendor protocol PDF's and the XGO library's write mode
MODE_READ = 0x02
MODE_REPLY = 0x12
WRITE_MODES = (MODE_WRITE, MODE_WRITE_PDF)

# ---------------------------------------------------------------------------------------
# Memory table (address: meaning)
# ---------------------------------------------------------------------------------------
STATUS = 0x00  # read, 1 byte
BATTERY = 0x01  # read, 1 byte, percent
PERFORM = 0x03  # 0/1: loop the built-in action
CALIBRATION = 0x04  # 0/1: software calibration (dangerous)
UPGRADE = 0x05
FIRMWARE_VERSION = 0x07  # read, 10 bytes, ASCII (DOGZILLALib decodes bytes 2..9)
GAIT_TYPE = 0x09  # trot 0, walk 1, high walk 2
MOTOR_LOAD = 0x20  # 0x01 unload all, 0x10+leg unload a leg, 0x20+leg load a leg, 0x00 load all
SERVO_ZERO = 0x21  # reset servo zero (debug)
VX = 0x30  # body speeds, 128 = 0
VY = 0x31
VYAW = 0x32
BODY_X = 0x33  # body translation x, y, height
BODY_Y = 0x34
BODY_Z = 0x35
BODY_ROLL = 0x36  # body attitude
BODY_PITCH = 0x37
BODY_YAW = 0x38
PERIODIC_ROT = 0x39  # 3 bytes: roll, pitch, yaw periods
MARK_TIME = 0x3C  # 0 off, else mark-time foot lift
MOVE_MODE = 0x3D  # pace: normal 0, slow 1, high 2
ACTION = 0x3E  # 1-19 built-in moves, 255 reset
LEG_POS = 0x40  # 12 bytes: vendor legs 1..4, x y z each
MOTOR_ANGLE = 0x50  # 12 bytes: motors 11, 12, 13, 21, ... 43
MOTOR_SPEED = 0x5C  # 1-255
STAND = 0x5D  # 1: return to the standing pose
IMU_BALANCE = 0x61  # IMU self-stabilisation on/off
IMU_ROLL = 0x62  # read, float32 little-endian, degrees
IMU_PITCH = 0x63
IMU_YAW = 0x64
IMU_RAW = 0x65  # read, 24 bytes (library 3.1.9 only)
PERIODIC_TRAN = 0x80  # 3 bytes: x, y, z periods

ACTION_RESET = 255
UNLOAD_ALL = 0x01
LOAD_ALL = 0x00
SPEED_ZERO = 128
FIRMWARE_LEN = 10
FLOAT_LEN = 4
IMU_RAW_LEN = 24
N_LEGS = 4
N_MOTORS = 12


@dataclass(frozen=True)
class Register:
    """One entry of the memory table.

    Attributes:
        name: the name used in this module.
        address: first address.
        size: bytes at that address (a read of the register asks for this many).
        access: ``"r"``, ``"w"`` or ``"rw"``.
        doc: what it means.
    """

    name: str
    address: int
    size: int
    access: str
    doc: str


REGISTERS: Tuple[Register, ...] = (
    Register("STATUS", STATUS, 1, "r", "status"),
    Register("BATTERY", BATTERY, 1, "r", "battery charge, %"),
    Register("PERFORM", PERFORM, 1, "w", "loop the built-in action 0/1"),
    Register("CALIBRATION", CALIBRATION, 1, "w", "software calibration 0/1"),
    Register("UPGRADE", UPGRADE, 1, "w", "firmware upgrade"),
    Register("FIRMWARE_VERSION", FIRMWARE_VERSION, FIRMWARE_LEN, "r", "firmware version"),
    Register("GAIT_TYPE", GAIT_TYPE, 1, "w", "trot 0, walk 1, high walk 2"),
    Register("MOTOR_LOAD", MOTOR_LOAD, 1, "w", "unload/load motors"),
    Register("SERVO_ZERO", SERVO_ZERO, 1, "w", "reset servo zero (debug)"),
    Register("VX", VX, 1, "w", "forward speed, 128 = 0"),
    Register("VY", VY, 1, "w", "sideways speed, 128 = 0"),
    Register("VYAW", VYAW, 1, "w", "turn rate, 128 = 0"),
    Register("BODY_X", BODY_X, 1, "w", "body translation x"),
    Register("BODY_Y", BODY_Y, 1, "w", "body translation y"),
    Register("BODY_Z", BODY_Z, 1, "w", "body height"),
    Register("BODY_ROLL", BODY_ROLL, 1, "w", "body roll"),
    Register("BODY_PITCH", BODY_PITCH, 1, "w", "body pitch"),
    Register("BODY_YAW", BODY_YAW, 1, "w", "body yaw"),
    Register("PERIODIC_ROT", PERIODIC_ROT, 3, "w", "periodic rotation roll, pitch, yaw"),
    Register("MARK_TIME", MARK_TIME, 1, "w", "mark time, 0 off"),
    Register("MOVE_MODE", MOVE_MODE, 1, "w", "pace normal 0, slow 1, high 2"),
    Register("ACTION", ACTION, 1, "w", "built-in action 1-19, 255 reset"),
    Register("LEG_POS", LEG_POS, 12, "w", "foot positions, legs 1-4, x y z"),
    Register("MOTOR_ANGLE", MOTOR_ANGLE, 12, "rw", "servo angles, motors 11..43"),
    Register("MOTOR_SPEED", MOTOR_SPEED, 1, "w", "servo speed 1-255"),
    Register("STAND", STAND, 1, "w", "1 returns to the standing pose"),
    Register("IMU_BALANCE", IMU_BALANCE, 1, "w", "IMU self-stabilisation 0/1"),
    Register("IMU_ROLL", IMU_ROLL, FLOAT_LEN, "r", "roll, float32 LE, deg"),
    Register("IMU_PITCH", IMU_PITCH, FLOAT_LEN, "r", "pitch, float32 LE, deg"),
    Register("IMU_YAW", IMU_YAW, FLOAT_LEN, "r", "yaw, float32 LE, deg"),
    Register("IMU_RAW", IMU_RAW, IMU_RAW_LEN, "r", "raw IMU (library 3.1.9)"),
    Register("PERIODIC_TRAN", PERIODIC_TRAN, 3, "w", "periodic translation x, y, z"),
)
REGISTER_BY_ADDRESS: Dict[int, Register] = {reg.address: reg for reg in REGISTERS}


def register_name(address: int) -> str:
    """Name of the register at (or covering) ``address``, e.g. ``"LEG_POS+3"``."""
    reg = REGISTER_BY_ADDRESS.get(address)
    if reg is not None:
        return reg.name
    for reg in REGISTERS:
        if reg.address < address < reg.address + reg.size and reg.size in (3, 12):
            return f"{reg.name}+{address - reg.address}"
    return f"0x{address:02X}"


# ---------------------------------------------------------------------------------------
# Value <-> byte maps
# ---------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------
class Frame(NamedTuple):
    """One decoded frame."""

    mode: int
    address: int
    data: bytes


def checksum(length: int, mode: int, address: int, data: Sequence[int]) -> int:
    """CHK = 255 - ((LEN + MODE + ADDR + sum(DATA)) mod 256)."""
    return 255 - ((length + mode + address + sum(data)) % 256)


def _check_byte(name: str, value: int) -> None:
    if not isinstance(value, (int, np.integer)) or not 0 <= int(value) <= 0xFF:
        raise ValueError(f"{name} must be a byte 0-255, got {value!r}")


def encode_frame(mode: int, address: int, data: Union[bytes, Sequence[int]] = b"") -> bytes:
    """Any frame: header, LEN, MODE, ADDR, DATA, CHK, tail."""
    _check_byte("mode", mode)
    _check_byte("address", address)
    payload = bytes(bytearray(int(b) for b in data)) if not isinstance(data, bytes) else data
    if len(payload) > MAX_DATA:
        raise ValueError(f"a frame carries at most {MAX_DATA} data bytes, got {len(payload)}")
    length = len(payload) + FRAME_OVERHEAD
    chk = checksum(length, mode, address, payload)
    return HEADER + bytes((length, mode, address)) + payload + bytes((chk,)) + TAIL


def encode_write(address: int, data: Union[bytes, Sequence[int]], mode: int = MODE_WRITE) -> bytes:
    """A write of ``data`` to consecutive addresses from ``address``.

    Args:
        address: first register address.
        data: one or more bytes.
        mode: :data:`MODE_WRITE` (0x01, DOGZILLALib, default) or :data:`MODE_WRITE_PDF`
            (0x00, the vendor protocol PDF and the XGO library).
    """
    if mode not in WRITE_MODES:
        raise ValueError(f"write mode must be 0x01 or 0x00, got 0x{mode:02X}")
    if isinstance(data, (bytes, bytearray)):
        payload = bytes(data)
    else:
        for value in data:
            _check_byte("data", value)
        payload = bytes(bytearray(int(b) for b in data))
    if not payload:
        raise ValueError("a write needs at least one data byte")
    return encode_frame(mode, address, payload)


def encode_read(address: int, n: int) -> bytes:
    """A read request for ``n`` bytes from ``address`` (MODE 0x02, one data byte N)."""
    if not isinstance(n, (int, np.integer)) or not 1 <= int(n) <= MAX_DATA:
        raise ValueError(f"a read asks for 1-{MAX_DATA} bytes, got {n!r}")
    return encode_frame(MODE_READ, address, bytes((int(n),)))


def encode_reply(address: int, data: bytes) -> bytes:
    """A reply frame (MODE 0x12), as the robot sends it (used by the emulator)."""
    return encode_frame(MODE_REPLY, address, data)


@dataclass
class ParserStats:
    """What a :class:`FrameParser` accepted and dropped."""

    frames: int = 0
    noise_bytes: int = 0  # bytes before a header, discarded
    bad_length: int = 0  # LEN < 8 or above the parser's maximum
    bad_checksum: int = 0
    bad_tail: int = 0
    resyncs: int = 0  # pending candidates abandoned by resync()

    @property
    def dropped(self) -> int:
        """Candidate frames rejected (each costs one byte and a rescan)."""
        return self.bad_length + self.bad_checksum + self.bad_tail + self.resyncs


class FrameParser:
    """Incremental frame decoder that never raises and never returns a corrupted frame.

    Bytes are buffered until a header ``55 00`` is found; the frame's LEN says how many
    bytes to wait for. A candidate is accepted only if its LEN is plausible, its checksum
    matches and its tail is ``00 AA``. A rejected candidate costs only its first byte: the
    search for the next header restarts one byte after the rejected header, so a good
    frame that a truncated one swallowed is still found, and a ``55 00`` inside a frame's
    data is never taken as a header while that frame is intact.

    Args:
        max_frame_len: candidates whose LEN exceeds this are rejected at once (a driver
            that knows its longest reply keeps a corrupted LEN from stalling it).
    """

    def __init__(self, max_frame_len: int = MAX_FRAME_LEN) -> None:
        if not FRAME_OVERHEAD <= max_frame_len <= MAX_FRAME_LEN:
            raise ValueError(f"max_frame_len must be in [8, 255], got {max_frame_len}")
        self.max_frame_len = max_frame_len
        self._buf = bytearray()
        self.stats = ParserStats()

    @property
    def pending(self) -> int:
        """Bytes held back, waiting for the rest of a frame (or of a header)."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget buffered bytes (counted as noise)."""
        self.stats.noise_bytes += len(self._buf)
        self._buf.clear()

    def resync(self) -> List[Frame]:
        """Give up on the pending candidate (its bytes will not arrive) and rescan.

        Call this after a timeout: a frame whose LEN was corrupted upwards would otherwise
        hold back the frames behind it until enough bytes arrive.

        Returns:
            Frames found in the bytes that were held back.
        """
        if len(self._buf) >= 2 and self._buf[:2] == HEADER:
            self.stats.resyncs += 1
            del self._buf[:1]
        return self.feed(b"")

    def flush(self) -> List[Frame]:
        """Resync until no candidate is pending (end of a stream): every frame held back."""
        frames: List[Frame] = []
        while self._buf[:2] == HEADER:
            frames.extend(self.resync())
        return frames

    def feed(self, data: bytes) -> List[Frame]:
        """Add received bytes; return the frames they complete, in order."""
        self._buf.extend(data)
        frames: List[Frame] = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 1 if buf[-1:] == HEADER[:1] else 0
                self.stats.noise_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                self.stats.noise_bytes += start
                del buf[:start]
            if len(buf) < 3:
                break
            length = buf[2]
            if length < FRAME_OVERHEAD or length > self.max_frame_len:
                self.stats.bad_length += 1
                del buf[:1]
                continue
            if len(buf) < length:
                break
            mode, address = buf[3], buf[4]
            data_bytes = bytes(buf[5 : length - 3])
            if buf[length - 3] != checksum(length, mode, address, data_bytes):
                self.stats.bad_checksum += 1
                del buf[:1]
                continue
            if buf[length - 2 : length] != TAIL:
                self.stats.bad_tail += 1
                del buf[:1]
                continue
            frames.append(Frame(mode, address, data_bytes))
            self.stats.frames += 1
            del buf[:length]
        return frames


def parse_frames(data: bytes) -> List[Frame]:
    """Every intact frame in ``data`` (a fresh parser; convenience for logs and tests)."""
    return FrameParser().feed(data)


# ---------------------------------------------------------------------------------------
# Human-readable frames (dry run, logs)
# ---------------------------------------------------------------------------------------
_MODE_NAMES = {
    MODE_WRITE: "write",
    MODE_WRITE_PDF: "write0",
    MODE_READ: "read",
    MODE_REPLY: "reply",
}


def _per_leg(values: np.ndarray, unit: str) -> str:
    """``FL=(x,y,z) FR=(...) ... unit`` of a ``(4, 3)`` array in LEGS order."""
    legs = " ".join(
        f"{leg.name}=({values[leg.index, 0]:.1f},{values[leg.index, 1]:.1f},"
        f"{values[leg.index, 2]:.1f})"
        for leg in LEGS
    )
    return f"{legs} {unit}"


def describe_frame(frame: Frame) -> str:
    """One line: mode, register, raw bytes and, for the blocks this project sends, values."""
    mode = _MODE_NAMES.get(frame.mode, f"mode 0x{frame.mode:02X}")
    name = register_name(frame.address)
    raw = " ".join(f"{b:02X}" for b in frame.data)
    text = f"{mode:6s} {name:<16s} [{raw}]"
    values: Optional[str] = None
    if frame.mode in WRITE_MODES and frame.address == LEG_POS and len(frame.data) == N_MOTORS:
        values = _per_leg(decode_leg_positions(frame.data), "mm")
    elif frame.mode in WRITE_MODES and frame.address == MOTOR_ANGLE and len(frame.data) == 12:
        values = _per_leg(decode_motor_angles(frame.data), "deg")
    elif frame.mode == MODE_READ and len(frame.data) == 1:
        values = f"{frame.data[0]} bytes"
    return text if values is None else f"{text} {values}"
