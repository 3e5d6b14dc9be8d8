"""The virtual DOGZILLA S1: its memory table and command semantics, and its bodies.

:class:`VirtualDogzilla` is pure (frames in, reply frames out) with a pluggable *body*
(:class:`BodyBackend`) that turns commands into motion: :class:`KinematicBody` by default
(servo angles by the project's inverse kinematics, level IMU, no physics); ``--sim`` plugs
in :class:`dogzilla_gait.envs.emulated_body.SimBody` (handed in, never imported), which
steps the MuJoCo model with the received targets and reports its joint angles and
attitude (see :func:`make_body`). :mod:`dogzilla_gait.emulator.pty_emulator` serves it on a
pseudo-terminal. It stands where the firmware stands
(:func:`dogzilla_gait.deploy.wire.firmware.stand_servo_deg`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Optional, Protocol, Tuple

import numpy as np

from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.deploy.wire.firmware import stand_servo_deg
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    MOTOR_LIMIT_DEG,
    joint_angles_all,
    joint_to_servo,
    leg_frame_to_body,
)

DEFAULT_FIRMWARE = b"\x00\x00" + b"EMU-0.1\x00"
IDLE_RESYNC_S = 0.05  # a frame not completed within this is abandoned


class BodyBackend(Protocol):
    """What the emulator needs from a body: commands in, joint angles and attitude out.

    Feet and servo arrays are ``(4, 3)`` in LEGS order (feet in mm, leg frame; servos in
    degrees, joint order shoulder, thigh, calf). ``t_s`` is the emulator's monotonic time.
    """

    def reset(self) -> None:
        """Return to the initial state (the standing pose)."""

    def stand(self, t_s: float) -> None:
        """Go to the standing pose."""

    def command_feet(self, feet_mm: np.ndarray, t_s: float) -> None:
        """Move the feet to these leg-frame positions."""

    def command_motors(self, servo_deg: np.ndarray, t_s: float) -> None:
        """Move the servos to these angles."""

    def motor_angles_deg(self, t_s: float) -> np.ndarray:
        """Current servo angles."""

    def imu_deg(self, t_s: float) -> Tuple[float, float, float]:
        """Current roll, pitch, yaw (deg)."""

    def advance(self, t_s: float) -> None:
        """Let time pass up to ``t_s``, the last command held (called between frames)."""


class KinematicBody:
    """The default body: servos reach their targets at once, the body stays level.

    Foot targets go through the firmware's inverse kinematics: the project's, with this
    body's own calibration (geometry and servo zero; default the assumed ones), which may
    differ from what a client assumes. Results are clipped to MOTOR_LIMIT, as a servo
    cannot go further. No dynamics, no ground (the legs always move freely, as on a stand),
    no falling, yaw does not drift.
    """

    def __init__(self, calibration: Optional[Calibration] = None) -> None:
        self.calibration = calibration
        self._geometry = calibration.geometry if calibration is not None else DEFAULT_GEOMETRY
        self._stand = np.tile(stand_servo_deg(calibration), (registers.N_LEGS, 1))
        self._servo = self._stand.copy()

    def reset(self) -> None:
        self._servo = self._stand.copy()

    def stand(self, t_s: float) -> None:
        self.reset()

    def command_feet(self, feet_mm: np.ndarray, t_s: float) -> None:
        feet = leg_frame_to_body(feet_mm, None, self._geometry)
        q, reachable = joint_angles_all(feet, geometry=self._geometry, return_mask=True)
        servo = joint_to_servo(q, self.calibration)
        keep = ~np.asarray(reachable)
        servo[keep] = self._servo[keep]
        self.command_motors(servo, t_s)

    def command_motors(self, servo_deg: np.ndarray, t_s: float) -> None:
        self._servo = np.clip(servo_deg, MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1])

    def motor_angles_deg(self, t_s: float) -> np.ndarray:
        return self._servo.copy()

    def imu_deg(self, t_s: float) -> Tuple[float, float, float]:
        return (0.0, 0.0, 0.0)

    def advance(self, t_s: float) -> None:
        pass  # no dynamics: the servos are where they were sent


def make_body(
    name: str = "kinematic",
    calibration: Optional[Calibration] = None,
    lifted: bool = False,
    sim_body: Optional[Callable[..., BodyBackend]] = None,
) -> BodyBackend:
    """The body backend called ``name``: ``"kinematic"`` or ``"sim"``.

    The deploy package knows no simulator (it runs on the robot without MuJoCo): a
    ``"sim"`` body is made by ``sim_body``, a factory handed in from above (the command
    line hands in :class:`dogzilla_gait.envs.emulated_body.SimBody`).

    Args:
        name: ``"kinematic"`` or ``"sim"``.
        calibration: the (hidden) geometry and servo zero of the emulated robot.
        lifted: the robot on a stand: the simulated base is held in the air (the
            kinematic body has no ground anyway).

    Raises:
        ConfigError: unknown name, or ``"sim"`` without a ``sim_body`` factory.
    """
    if name == "kinematic":
        return KinematicBody(calibration)
    if name != "sim":
        raise ConfigError(f"unknown body backend {name!r}", "use 'kinematic' or 'sim'")
    if sim_body is None:
        raise ConfigError(
            "no simulated body was handed to the emulator",
            "run it as `dogzilla-gait emulate --sim`, or without --sim",
        )
    return sim_body(calibration=calibration, lifted=lifted)


@dataclass(frozen=True)
class Received:
    """A frame the emulator received: monotonic time (s), the frame, and whether the
    emulator was silent (not answering) at the time."""

    t: float
    frame: protocol.Frame
    silent: bool = False


class VirtualDogzilla:
    """The robot's memory table and command semantics (no I/O).

    Args:
        body: the body backend (default :class:`KinematicBody`).
        battery: battery charge, %.
        firmware: the 10 firmware bytes.
        clock: monotonic clock, s.
    """

    def __init__(
        self,
        body: Optional[BodyBackend] = None,
        battery: int = 80,
        firmware: bytes = DEFAULT_FIRMWARE,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.body: BodyBackend = body if body is not None else KinematicBody()
        self.clock = clock
        self.memory = bytearray(256)
        self.firmware = bytes(firmware[: registers.FIRMWARE_LEN]).ljust(
            registers.FIRMWARE_LEN, b"\0"
        )
        self.memory[registers.BATTERY] = int(battery)
        self.loaded = [True] * registers.N_LEGS  # vendor legs 1..4
        self.stand_count = 0
        self.reset()

    @property
    def battery(self) -> int:
        """Battery charge, %."""
        return self.memory[registers.BATTERY]

    @battery.setter
    def battery(self, value: int) -> None:
        self.memory[registers.BATTERY] = int(value)

    def reset(self) -> None:
        """Power-on state: speeds zero, standing, motors loaded."""
        for address in (registers.VX, registers.VY, registers.VYAW):
            self.memory[address] = registers.SPEED_ZERO
        self.memory[registers.MARK_TIME] = 0
        self.body.reset()
        self.memory[registers.MOTOR_ANGLE : registers.MOTOR_ANGLE + registers.N_MOTORS] = (
            bytemaps.encode_motor_angles(self.body.motor_angles_deg(self.clock()))
        )

    # --- reads ----------------------------------------------------------------------------
    def read(self, address: int, n: int) -> bytes:
        """The bytes a read of ``n`` from ``address`` returns (padded/truncated to n)."""
        t = self.clock()
        if address == registers.FIRMWARE_VERSION:
            data = self.firmware
        elif address in (registers.IMU_ROLL, registers.IMU_PITCH, registers.IMU_YAW):
            data = bytemaps.encode_float(self.body.imu_deg(t)[address - registers.IMU_ROLL])
        elif address == registers.IMU_RAW:
            data = bytes(registers.IMU_RAW_LEN)
        elif address == registers.MOTOR_ANGLE:
            data = bytemaps.encode_motor_angles(self.body.motor_angles_deg(t))
        else:
            data = bytes(self.memory[address : address + n])
        return bytes(data[:n]).ljust(n, b"\0")

    # --- writes ---------------------------------------------------------------------------
    def write(self, address: int, data: bytes) -> None:
        """Apply a write to consecutive registers from ``address``."""
        t = self.clock()
        end = min(address + len(data), len(self.memory))
        self.memory[address:end] = data[: end - address]
        touched = range(address, end)
        if any(registers.LEG_POS <= a < registers.LEG_POS + registers.N_MOTORS for a in touched):
            feet = bytemaps.decode_leg_positions(
                bytes(self.memory[registers.LEG_POS : registers.LEG_POS + registers.N_MOTORS])
            )
            self.body.command_feet(feet, t)
        if any(
            registers.MOTOR_ANGLE <= a < registers.MOTOR_ANGLE + registers.N_MOTORS for a in touched
        ):
            angles = bytemaps.decode_motor_angles(
                bytes(self.memory[registers.MOTOR_ANGLE : registers.MOTOR_ANGLE + 12])
            )
            self.body.command_motors(angles, t)
        if registers.STAND in touched and self.memory[registers.STAND] == 1:
            self.stand_count += 1
            self.body.stand(t)
        if registers.ACTION in touched and self.memory[registers.ACTION] == registers.ACTION_RESET:
            self.reset()
        if registers.MOTOR_LOAD in touched:
            value = self.memory[registers.MOTOR_LOAD]
            if value in (registers.UNLOAD_ALL, registers.LOAD_ALL):
                self.loaded = [value == registers.LOAD_ALL] * registers.N_LEGS
            elif 0x11 <= value <= 0x14 or 0x21 <= value <= 0x24:
                self.loaded[(value & 0x0F) - 1] = value >= 0x20

    def handle(self, frame: protocol.Frame) -> Optional[bytes]:
        """Apply one received frame; return the reply frame (reads) or None."""
        if frame.mode in protocol.WRITE_MODES and frame.data:
            self.write(frame.address, frame.data)
            return None
        if frame.mode == protocol.MODE_READ and len(frame.data) == 1 and frame.data[0] > 0:
            return protocol.encode_reply(frame.address, self.read(frame.address, frame.data[0]))
        return None

    def tick(self) -> None:
        """Let the body's time pass up to now (the emulator calls this between frames)."""
        self.body.advance(self.clock())

    def leg_positions_mm(self) -> np.ndarray:
        """The foot positions last written (mm, leg frame, LEGS order)."""
        return bytemaps.decode_leg_positions(
            bytes(self.memory[registers.LEG_POS : registers.LEG_POS + registers.N_MOTORS])
        )
