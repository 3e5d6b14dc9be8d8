"""Serial driver of the DOGZILLA S1: typed commands over :mod:`dogzilla_gait.deploy.wire.protocol`.

:class:`Dogzilla` is a thin class over two seams: the pure limit checks and frame builders of
:mod:`dogzilla_gait.deploy.wire.frames` and the paced, locked, retried transport of
:class:`~dogzilla_gait.deploy.wire.link.SerialLink` (device path or pyserial URL).

Safety (the robot can be hurt):

- every foot position and servo angle is checked against LEG_LIMIT / MOTOR_LIMIT before a
  byte is sent (the pure checks and frame builders of :mod:`dogzilla_gait.deploy.wire.frames`);
  a violation raises :class:`~dogzilla_gait.errors.SafetyError` and sends nothing;
- reads are bounded, traffic is serialised and paced, and a port has one user at a time:
  the guarantees of :class:`~dogzilla_gait.deploy.wire.link.SerialLink`;
- used as a context manager, the driver sends *stop* then *stand* on every way out
  (normal exit, exception, and the signals that end a session: SIGHUP when the terminal
  or ssh session closes, SIGINT, SIGQUIT, SIGTERM), then reads back what it can to
  confirm them (:meth:`Dogzilla.safe_stop`). A signal that arrives while a frame is being
  written is deferred until the frame is complete, so the robot never sees half a frame
  followed by the stop; signals after the first are only recorded, so a second Ctrl-C
  cannot interrupt the stop. SIGKILL and power loss cannot be caught: the robot then
  holds the last pose it was sent.

Leg and motor order: methods take arrays in the project's LEGS order (FL, FR, RL, RR) and
joint order (shoulder, thigh, calf); on the wire they go in the vendor's leg order
(1 LF, 2 RF, 3 RR, 4 LR, via ``leg.vendor_id``) and motor order (11 calf, 12 thigh,
13 shoulder, 21, ...).
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType
from typing import Any, Dict, List, NamedTuple, Optional, Tuple, Type

import numpy as np

from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.deploy.wire.frames import (
    body_speed_frames,
    check_motor_angle,
    leg_position_frames,
    motor_angle_frames,
    single_leg_frames,
    stand_frames,
    stop_frames,
)
from dogzilla_gait.deploy.wire.link import DEFAULT_PORT, SerialLink
from dogzilla_gait.deploy.wire.session import SessionEnded, session_signals
from dogzilla_gait.deploy.wire.stopping import STOP_CONFIRM_S, StopConfirmation, StopOutcome
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.kinematics import get_leg


class Imu(NamedTuple):
    """IMU attitude, degrees (the firmware's float32 registers 0x62-0x64)."""

    roll_deg: float
    pitch_deg: float
    yaw_deg: float


class Dogzilla(SerialLink):
    """The robot over a serial link.

    Args:
        port: device path or pyserial URL (``loop://``, ``socket://host:port``, ``spy://...``).
        calibration: this robot's geometry and servo zero, for reading its feet back
            from the servo angles when a stop is confirmed (None: the assumed ones).
        per_byte: send LEG_POS/MOTOR_ANGLE blocks one byte per frame as the vendor library
            does, instead of one 12-byte frame.
        handle_signals: as a context manager, turn SIGHUP, SIGINT, SIGQUIT and SIGTERM into
            :class:`SessionEnded` (a KeyboardInterrupt, deferred past a frame being
            written) so that the exit path stops the robot.
        restore_signals: restore the previous signal handlers on exit. A program that ends
            after the robot was stopped passes False: a late Ctrl-C is then only recorded
            (:attr:`ended_by` keeps the first) and never interrupts the way out.
        **link_options: the transport's keyword arguments, as :class:`SerialLink` takes
            them (``baudrate``, ``timeout_s``, ``retries``, ``bad_reply_retries``,
            ``write_mode``, ``min_interval_s``, ``lock_dir``, ``log_size``,
            ``serial_factory``).

    Raises:
        LinkError: as :class:`SerialLink` raises it (the port cannot be opened or is held).
    """

    def __init__(
        self,
        port: str = DEFAULT_PORT,
        *,
        calibration: Optional[Calibration] = None,
        per_byte: bool = False,
        handle_signals: bool = True,
        restore_signals: bool = True,
        **link_options: Any,
    ) -> None:
        # This robot's geometry and servo zero: how its servo read-backs become feet when
        # the stop is confirmed (None: the assumed ones).
        self.calibration = calibration
        self.per_byte = per_byte
        self.handle_signals, self.restore_signals = handle_signals, restore_signals
        self.ended_by: Optional[int] = None  # the first session-ending signal received
        self._deferred_signal: Optional[int] = None
        self._quiet = False
        self.last_stop: Optional[StopOutcome] = None  # the last safe_stop's outcome
        # Servo angles (deg) last read back, until a command moves them: where the robot is.
        self.last_servo_read_deg: Optional[np.ndarray] = None
        self._stopping = False
        self._old_handlers: Dict[int, Any] = {}
        self._stopped_clean = False
        super().__init__(port, **link_options)

    # --- hooks of the link ------------------------------------------------------------
    def _commanded(self) -> None:
        self._stopped_clean = False
        self.last_servo_read_deg = None  # a command may move the servos

    def _frame_done(self) -> None:
        if self._deferred_signal is not None and not self._stopping:
            signum, self._deferred_signal = self._deferred_signal, None
            raise SessionEnded(signum)  # deferred until the frame was complete

    # --- typed reads ----------------------------------------------------------------
    def read_status(self) -> int:
        """Status register (0x00)."""
        return self.read(registers.STATUS, 1)[0]

    def read_battery(self) -> int:
        """Battery charge, %."""
        return self.read(registers.BATTERY, 1)[0]

    def read_firmware(self) -> str:
        """Firmware version string (as DOGZILLALib decodes it: bytes 2..9)."""
        return bytemaps.decode_firmware(
            self.read(registers.FIRMWARE_VERSION, registers.FIRMWARE_LEN)
        )

    def read_motor_angles(self) -> np.ndarray:
        """Servo angles, deg (servo frame), ``(4, 3)``: LEGS order, (shoulder, thigh, calf).

        Resolution one byte step: calf 0.51°, thigh 0.62°, shoulder 0.24°.
        """
        angles = bytemaps.decode_motor_angles(self.read(registers.MOTOR_ANGLE, registers.N_MOTORS))
        self.last_servo_read_deg = angles
        return angles

    def read_imu(self) -> Imu:
        """Roll, pitch, yaw (deg) from the IMU's three float32 registers."""
        values = [
            bytemaps.decode_float(self.read(a, registers.FLOAT_LEN))
            for a in (registers.IMU_ROLL, registers.IMU_PITCH, registers.IMU_YAW)
        ]
        return Imu(*values)

    # --- typed writes (limits checked before sending) -------------------------------------
    def write_leg_positions(self, feet_mm: np.ndarray, per_byte: Optional[bool] = None) -> float:
        """Set all four feet (mm, leg frame, ``(4, 3)`` in LEGS order).

        Args:
            feet_mm: x forward, y left, z down from the thigh joint.
            per_byte: one frame per byte (vendor) instead of one 12-byte frame; default
                the driver's ``per_byte``.

        Raises:
            SafetyError: a coordinate is outside LEG_LIMIT (nothing sent).
        """
        single = self.per_byte if per_byte is None else per_byte
        return self.write_frames(leg_position_frames(feet_mm, self.write_mode, single))

    def write_leg(self, leg: Any, xyz_mm: Tuple[float, float, float]) -> float:
        """Set one foot (a Leg, name or LEGS index), vendor-style: three one-byte frames."""
        return self.write_frames(single_leg_frames(get_leg(leg).index, xyz_mm, self.write_mode))

    def write_motor_angles(self, servo_deg: np.ndarray, per_byte: Optional[bool] = None) -> float:
        """Set all twelve servos (deg, servo frame, ``(4, 3)``: LEGS order, joint order).

        Raises:
            SafetyError: an angle is outside MOTOR_LIMIT (nothing sent).
        """
        single = self.per_byte if per_byte is None else per_byte
        return self.write_frames(motor_angle_frames(servo_deg, self.write_mode, single))

    def write_motor(self, motor_id: int, angle_deg: float) -> float:
        """Set one servo by vendor motor id (11..43), degrees in the servo frame.

        Raises:
            SafetyError: the angle is outside MOTOR_LIMIT (nothing sent).
        """
        address = bytemaps.motor_address(motor_id)
        return self.write(address, bytes((check_motor_angle(motor_id, angle_deg),)))

    def set_body_speed(self, vx: float = 0.0, vy: float = 0.0, vyaw: float = 0.0) -> None:
        """Walk with the firmware's own gait (vendor units: |vx| <= 25, |vy| <= 18,
        |vyaw| <= 100)."""
        self.write_frames(body_speed_frames(vx, vy, vyaw, self.write_mode))

    def stop(self) -> None:
        """Vendor ``stop()``: zero speeds and mark time."""
        self.write_frames(stop_frames(self.write_mode))

    def stand(self) -> None:
        """Return to the standing pose (0x5D = 1)."""
        self.write_frames(stand_frames(self.write_mode))

    def reset(self) -> None:
        """Vendor ``reset()``: action 255 (stops and returns every parameter to its start)."""
        self.write(registers.ACTION, bytes((registers.ACTION_RESET,)))

    def load_motors(self, leg: Any = None) -> None:
        """Power the servos: all (``leg=None``) or one leg (a Leg, name or index)."""
        value = registers.LOAD_ALL if leg is None else 0x20 + get_leg(leg).vendor_id
        self.write(registers.MOTOR_LOAD, bytes((value,)))

    def unload_motors(self, leg: Any = None) -> None:
        """Let the servos go limp: all (``leg=None``) or one leg. The robot falls!"""
        value = registers.UNLOAD_ALL if leg is None else 0x10 + get_leg(leg).vendor_id
        self.write(registers.MOTOR_LOAD, bytes((value,)))

    def set_motor_speed(self, speed: int) -> None:
        """Servo speed 1-255 (only for single-servo commands, per the vendor)."""
        if not 1 <= int(speed) <= 255:
            raise SafetyError(f"motor speed {speed} not in [1, 255], nothing sent", "use 1-255")
        self.write(registers.MOTOR_SPEED, bytes((int(speed),)))

    # --- stopping -------------------------------------------------------------------------
    def safe_stop(self, confirm_s: float = STOP_CONFIRM_S) -> StopOutcome:
        """Send stop, then stand, and confirm them; never raises. Signals are deferred.

        Then the speed registers and the servo angles are read back, and both are sent
        again while the robot has not confirmed, for at most ``confirm_s``
        (:class:`~dogzilla_gait.deploy.wire.stopping.StopConfirmation`).

        Args:
            confirm_s: time budget of the confirmation, s (0: send only).
        """
        if self._ser is None:
            return StopOutcome(False, f"could not send stop/stand: {self.port} is closed")
        self._stopping = True
        try:
            self.last_stop = StopConfirmation(self, confirm_s).run()
            self._stopped_clean = self.last_stop.sent
            return self.last_stop
        finally:
            self._stopping = False

    def last_commands(self, n: int = 5) -> List[protocol.Frame]:
        """The last ``n`` write frames sent (read requests left out), oldest first."""
        writes = [s.frame for s in self.sent if s.frame.mode in protocol.WRITE_MODES]
        return writes[-n:]

    # --- context manager --------------------------------------------------------------
    def _on_signal(self, signum: int, frame: Optional[FrameType]) -> None:
        if self.ended_by is not None or self._quiet:
            self.ended_by = signum if self.ended_by is None else self.ended_by
            return  # the session is ending already: nothing may interrupt the stop
        self.ended_by = signum
        if self._in_write or self._stopping:
            self._deferred_signal = signum
            return
        raise SessionEnded(signum)

    def __enter__(self) -> Dogzilla:
        if self.handle_signals and threading.current_thread() is threading.main_thread():
            for sig in session_signals():
                self._old_handlers[sig] = signal.getsignal(sig)
                signal.signal(sig, self._on_signal)
        return self

    def __exit__(
        self,
        exc_type: Optional[Type[BaseException]],
        exc: Optional[BaseException],
        tb: Optional[TracebackType],
    ) -> None:
        try:
            if not self._stopped_clean:
                self.safe_stop()
        finally:
            if self.restore_signals:
                self.restore_signal_handlers()
            else:  # the handler stays, quiet: it only records (see restore_signals)
                self._quiet = True
            self.close()

    def restore_signal_handlers(self) -> None:
        """Put back the signal handlers that were in place before ``with``."""
        for sig, handler in self._old_handlers.items():
            signal.signal(sig, handler)
        self._old_handlers.clear()
