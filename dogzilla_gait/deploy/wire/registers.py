"""The DOGZILLA S1's memory table: every register's address, size, access and meaning.

A new wire register goes here: its address constant, and a :class:`Register` row in
:data:`REGISTERS` (which names it in logs and dry runs). Facts from the vendor's protocol
document and DOGZILLALib 2.0.7 (``shared/reference/dogzilla-s1.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Tuple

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
