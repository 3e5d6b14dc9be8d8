"""Serial driver of the DOGZILLA S1: typed commands over :mod:`dogzilla_gait.deploy.protocol`.

The port is opened with :func:`serial.serial_for_url`, so a device path (``/dev/ttyAMA0``),
``loop://``, ``socket://host:port`` and ``spy://PORT?file=log.txt`` all work.

Safety (the robot can be hurt):

- every foot position and servo angle is checked against LEG_LIMIT / MOTOR_LIMIT before a
  byte is sent (the pure checks and frame builders of :mod:`dogzilla_gait.deploy.frames`);
  a violation raises :class:`~dogzilla_gait.errors.SafetyError` and sends nothing;
- every read has a timeout and bounded retries, and all traffic is serialised by a lock
  (interleaved reads corrupt each other on the robot); commands are at least
  ``min_interval_s`` (1 ms, the vendor's advice) apart;
- a device path is used by one program at a time: a UUCP lock file and an exclusive
  (``flock``) open (:mod:`dogzilla_gait.deploy.portlock`); a second driver on the port is
  refused before it sends a byte, with the holder named;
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

import collections
import signal
import threading
import time
from dataclasses import dataclass
from types import FrameType, TracebackType
from typing import Any, Callable, Deque, Dict, List, NamedTuple, Optional, Tuple, Type

import numpy as np

from dogzilla_gait.deploy import protocol as P
from dogzilla_gait.deploy.frames import (
    body_speed_frames,
    check_motor_angle,
    leg_position_frames,
    motor_angle_frames,
    single_leg_frames,
    stand_frames,
    stop_frames,
)
from dogzilla_gait.deploy.portlock import (
    PortLock,
    busy_error,
    describe,
    flock_holder,
    is_device_path,
)
from dogzilla_gait.deploy.session import SessionEnded, session_signals
from dogzilla_gait.deploy.stopping import STOP_CONFIRM_S, StopConfirmation, StopOutcome
from dogzilla_gait.errors import LinkError, SafetyError
from dogzilla_gait.policies.calibration import Calibration
from dogzilla_gait.policies.kinematics import get_leg

DEFAULT_PORT = "/dev/ttyAMA0"
DEFAULT_BAUDRATE = P.BAUDRATE
DEFAULT_TIMEOUT_S = 0.5  # the vendor library's read timeout
DEFAULT_RETRIES = 3
DEFAULT_BAD_REPLY_RETRIES = 20
MIN_INTERVAL_S = P.MIN_COMMAND_GAP_S
POLL_S = 0.001  # serial read granularity inside a read's own deadline
# Longest reply this driver asks for is 24 bytes (raw IMU); allow for replies that carry
# more than asked (one project saw 15 for 12) but reject absurd LENs at once.
MAX_REPLY_LEN = P.FRAME_OVERHEAD + 40
REPLY_GRACE_S = 0.003  # wait this much beyond the bytes still due of a long reply


class Imu(NamedTuple):
    """IMU attitude, degrees (the firmware's float32 registers 0x62-0x64)."""

    roll_deg: float
    pitch_deg: float
    yaw_deg: float


class SentFrame(NamedTuple):
    """A frame the driver wrote, with its monotonic send time (s)."""

    t: float
    frame: P.Frame


@dataclass
class DriverStats:
    """Traffic counters of one :class:`Dogzilla`."""

    writes: int = 0
    read_requests: int = 0  # request frames sent (every attempt)
    reads_ok: int = 0
    retries: int = 0  # attempts beyond the first of each read
    reads_failed: int = 0  # reads that gave up (raised or returned None)
    bytes_sent: int = 0
    bytes_received: int = 0


class _BadReply(Exception):
    pass


def _link_errors() -> Tuple[Type[BaseException], ...]:
    """Exceptions that mean the port failed (termios.error is not an OSError)."""
    import serial

    errors: Tuple[Type[BaseException], ...] = (serial.SerialException, OSError)
    try:
        import termios
    except ImportError:  # not on POSIX
        return errors
    return errors + (termios.error,)


class Dogzilla:
    """The robot over a serial link.

    Args:
        port: device path or pyserial URL (``loop://``, ``socket://host:port``, ``spy://...``).
        baudrate: 115200 on the S1.
        timeout_s: how long one read attempt waits for its reply.
        retries: attempts of a read that may time out beyond the first, before it gives
            up (LinkError).
        bad_reply_retries: attempts that may end in a corrupted reply (a noisy but live
            link) before a read gives up.
        write_mode: :data:`~protocol.MODE_WRITE` (0x01, DOGZILLALib) or
            :data:`~protocol.MODE_WRITE_PDF` (0x00, the vendor PDF and XGO library).
        per_byte: send LEG_POS/MOTOR_ANGLE blocks one byte per frame as the vendor library
            does, instead of one 12-byte frame.
        min_interval_s: least time between two commands.
        handle_signals: as a context manager, turn SIGHUP, SIGINT, SIGQUIT and SIGTERM into
            :class:`SessionEnded` (a KeyboardInterrupt, deferred past a frame being
            written) so that the exit path stops the robot.
        restore_signals: restore the previous signal handlers on exit. A program that ends
            after the robot was stopped passes False: a late Ctrl-C is then only recorded
            (:attr:`ended_by` keeps the first) and never interrupts the way out.
        lock_dir: directory of the port's lock file (default ``$DOGZILLA_LOCK_DIR`` or
            /var/lock; device paths only).
        calibration: this robot's geometry and servo zero, for reading its feet back
            from the servo angles when a stop is confirmed (None: the assumed ones).
        serial_factory: replaces :func:`serial.serial_for_url` (tests).

    Raises:
        LinkError: the port cannot be opened (the message names the port and the cause),
            or another program holds it (the message names it).
    """

    def __init__(
        self,
        port: str = DEFAULT_PORT,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retries: int = DEFAULT_RETRIES,
        bad_reply_retries: int = DEFAULT_BAD_REPLY_RETRIES,
        write_mode: int = P.MODE_WRITE,
        per_byte: bool = False,
        min_interval_s: float = MIN_INTERVAL_S,
        handle_signals: bool = True,
        restore_signals: bool = True,
        lock_dir: Optional[str] = None,
        calibration: Optional[Calibration] = None,
        log_size: int = 512,
        serial_factory: Optional[Callable[..., Any]] = None,
    ) -> None:
        if write_mode not in P.WRITE_MODES:
            raise ValueError(f"write_mode must be 0x01 or 0x00, got {write_mode!r}")
        if timeout_s <= 0 or retries < 0:
            raise ValueError("timeout_s must be > 0 and retries >= 0")
        self.port = port
        self.baudrate = baudrate
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.bad_reply_retries = int(bad_reply_retries)
        self.write_mode = write_mode
        self.per_byte = per_byte
        self.min_interval_s = float(min_interval_s)
        self.handle_signals = handle_signals
        self.restore_signals = restore_signals
        # This robot's geometry and servo zero: how its servo read-backs become feet when
        # the stop is confirmed (None: the assumed ones).
        self.calibration = calibration
        self.ended_by: Optional[int] = None  # the first session-ending signal received
        self.lock: Optional[PortLock] = None
        self._lock_dir = lock_dir
        self.stats = DriverStats()
        self.last_rx_t = -1.0  # monotonic time of the last byte received (any byte)
        self.sent: Deque[SentFrame] = collections.deque(maxlen=log_size)
        self._parser = P.FrameParser(max_frame_len=MAX_REPLY_LEN)
        self._lock = threading.RLock()
        self._last_command_t = -1.0
        self._in_write = False
        self._deferred_signal: Optional[int] = None
        self._quiet = False
        self.last_stop: Optional[StopOutcome] = None  # the last safe_stop's outcome
        # Servo angles (deg) last read back, until a command moves them: where the robot is.
        self.last_servo_read_deg: Optional[np.ndarray] = None
        self._stopping = False
        self._old_handlers: Dict[int, Any] = {}
        self._stopped_clean = False
        self._ser: Any = None
        self._open(serial_factory)

    # --- link ---------------------------------------------------------------------------
    def _open(self, factory: Optional[Callable[..., Any]]) -> None:
        import serial  # pyserial; imported here so that the protocol works without it

        make = factory or serial.serial_for_url
        options: Dict[str, Any] = dict(
            baudrate=self.baudrate, timeout=POLL_S, write_timeout=self.timeout_s
        )
        if is_device_path(self.port):
            self.lock = PortLock(self.port, self._lock_dir)
            self.lock.acquire()  # refuses a port another program has locked
            options["exclusive"] = True  # flock: refuses one locked without a lock file
        try:
            self._ser = make(self.port, **options)
        except (serial.SerialException, OSError, ValueError) as exc:
            if self.lock is not None:
                self.lock.release()
            holder = flock_holder(self.port) if "exclusive" in options else None
            if holder is not None or "exclusively lock" in str(exc):
                raise busy_error(
                    self.port, describe(holder) if holder else "another program (flock)"
                ) from None
            raise LinkError(
                f"cannot open {self.port}: {exc}",
                "check the port name (robot: /dev/ttyAMA0) and that no other program uses it",
            ) from None

    @property
    def is_open(self) -> bool:
        """True while the port is open."""
        return self._ser is not None and bool(getattr(self._ser, "is_open", True))

    def close(self) -> None:
        """Close the port (no stop is sent: use the context manager or :meth:`safe_stop`)."""
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001 - closing a vanished port must not mask the cause
                pass
        if self.lock is not None:
            self.lock.release()

    def _link_error(self, what: str, exc: BaseException) -> LinkError:
        return LinkError(
            f"{self.port}: {what} failed: {exc}",
            "check that the robot is on and the cable/port is connected",
        )

    def _pace(self) -> None:
        wait = self._last_command_t + self.min_interval_s - time.monotonic()
        if wait > 0:
            time.sleep(wait)

    def _send(self, frame: bytes) -> float:
        """Write one frame; returns its send time. Signals are deferred meanwhile."""

        if self._ser is None:
            raise LinkError(f"{self.port}: the port is closed", "open a new Dogzilla")
        self._pace()
        self._in_write = True
        try:
            t = time.monotonic()
            self._ser.write(frame)
            self._last_command_t = time.monotonic()
        except _link_errors() as exc:
            raise self._link_error("write", exc) from None
        finally:
            self._in_write = False
        self.stats.bytes_sent += len(frame)
        self.sent.append(SentFrame(t, P.parse_frames(frame)[0]))
        if self._deferred_signal is not None and not self._stopping:
            signum, self._deferred_signal = self._deferred_signal, None
            raise SessionEnded(signum)  # deferred until the frame was complete
        return t

    # --- raw register access ------------------------------------------------------------
    def write(self, address: int, data: bytes) -> float:
        """Write bytes to consecutive registers from ``address`` (no limit check: raw).

        Returns:
            The monotonic time the frame was handed to the port.
        """
        frame = P.encode_write(address, data, self.write_mode)
        with self._lock:
            self._stopped_clean = False
            self.last_servo_read_deg = None  # a command may move the servos
            t = self._send(frame)
            self.stats.writes += 1
            return t

    def write_frames(self, frames: List[bytes]) -> float:
        """Send pre-built write frames in order (from :func:`leg_position_frames` and the
        other builders, which check the limits); returns the first frame's send time."""
        with self._lock:
            self._stopped_clean = False
            self.last_servo_read_deg = None  # a command may move the servos
            t0 = -1.0
            for frame in frames:
                t = self._send(frame)
                self.stats.writes += 1
                t0 = t if t0 < 0 else t0
            return t0

    def read(
        self,
        address: int,
        n: int,
        *,
        timeout_s: Optional[float] = None,
        retries: Optional[int] = None,
    ) -> bytes:
        """Read ``n`` bytes from ``address``: request, wait for the 0x12 reply, retry.

        The reply is parsed by its LEN; it may carry more than ``n`` bytes (all returned).
        Two budgets bound the attempts: ``retries`` timeouts (a dead link costs at most
        ``(1 + retries) * timeout_s``) and ``bad_reply_retries`` corrupted replies (cheap:
        a corrupted reply is recognised as soon as it has arrived).

        Raises:
            LinkError: a budget ran out, or the port failed.
        """
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        max_timeouts = self.retries if retries is None else int(retries)
        timeouts = bad = 0
        cause = "no reply"
        with self._lock:
            while True:
                try:
                    data = self._read_once(address, n, time.monotonic() + timeout)
                except _BadReply as exc:
                    cause = str(exc)
                    bad += 1
                    if bad > self.bad_reply_retries:
                        break
                else:
                    if data is not None:
                        self.stats.reads_ok += 1
                        return data
                    cause = f"no reply within {timeout * 1000:.0f} ms"
                    timeouts += 1
                    if timeouts > max_timeouts:
                        break
                self.stats.retries += 1
            self.stats.reads_failed += 1
        raise LinkError(
            f"{self.port}: read of {P.register_name(address)} (0x{address:02X}, {n} bytes) "
            f"failed after {timeouts + bad} attempts: {cause}",
            "check that the robot is on, the baud rate is 115200 and nothing else uses the port",
        )

    def poll(self, address: int, n: int, until: float, attempt_s: float = 0.010) -> Optional[bytes]:
        """Read with as many attempts as fit before the monotonic time ``until``.

        Returns None (no exception) when no valid reply came in time; raises LinkError only
        when the port itself fails. The replay's heartbeat.
        """
        with self._lock:
            first = True
            while time.monotonic() + 0.0005 < until:
                if not first:
                    self.stats.retries += 1
                first = False
                end = min(until, time.monotonic() + attempt_s)
                try:
                    data = self._read_once(address, n, end)
                except _BadReply:
                    continue
                if data is not None:
                    self.stats.reads_ok += 1
                    return data
            self.stats.reads_failed += 1
            return None

    def _read_once(self, address: int, n: int, end: float) -> Optional[bytes]:

        ser = self._ser
        if ser is None:
            raise LinkError(f"{self.port}: the port is closed", "open a new Dogzilla")
        request = P.encode_read(address, n)
        try:
            if ser.in_waiting:  # a late reply to an earlier request: the robot is there
                self.last_rx_t = time.monotonic()
            ser.reset_input_buffer()
        except _link_errors() as exc:
            raise self._link_error("flush", exc) from None
        self._parser.reset()
        self._send(request)
        self.stats.read_requests += 1
        received = 0
        expected = n + P.FRAME_OVERHEAD
        give_up = end
        while True:
            try:
                waiting = ser.in_waiting
                chunk = ser.read(waiting if waiting else 1)
            except _link_errors() as exc:
                raise self._link_error("read", exc) from None
            if chunk:
                self.last_rx_t = time.monotonic()
            received += len(chunk)
            self.stats.bytes_received += len(chunk)
            frames = self._parser.feed(chunk) if chunk else []
            if not frames and time.monotonic() >= give_up:
                frames = self._parser.resync()
                if not frames:
                    if received >= expected:
                        raise _BadReply("corrupted reply")
                    return None
            for frame in frames:
                if frame.mode != P.MODE_REPLY or frame.address != address:
                    # An echo (loop://) or a stale reply: not evidence of corruption.
                    received -= len(frame.data) + P.FRAME_OVERHEAD
                    continue
                if len(frame.data) < n:
                    raise _BadReply(f"short reply: {len(frame.data)} of {n} bytes")
                return frame.data
            if received >= expected and give_up == end:
                if self._parser.pending == 0:
                    # A whole reply's worth of bytes arrived and nothing is pending: it
                    # was corrupted; no need to wait for the timeout.
                    raise _BadReply("corrupted reply")
                # A frame is pending: a reply longer than asked for, or a corrupted LEN.
                # Wait only as long as the longest acceptable reply takes to arrive.
                extra = (MAX_REPLY_LEN - expected) * P.BITS_PER_BYTE / self.baudrate
                give_up = min(end, time.monotonic() + REPLY_GRACE_S + extra)

    # --- typed reads ----------------------------------------------------------------
    def read_status(self) -> int:
        """Status register (0x00)."""
        return self.read(P.STATUS, 1)[0]

    def read_battery(self) -> int:
        """Battery charge, %."""
        return self.read(P.BATTERY, 1)[0]

    def read_firmware(self) -> str:
        """Firmware version string (as DOGZILLALib decodes it: bytes 2..9)."""
        return P.decode_firmware(self.read(P.FIRMWARE_VERSION, P.FIRMWARE_LEN))

    def read_motor_angles(self) -> np.ndarray:
        """Servo angles, deg (servo frame), ``(4, 3)``: LEGS order, (shoulder, thigh, calf).

        Resolution one byte step: calf 0.51°, thigh 0.62°, shoulder 0.24°.
        """
        angles = P.decode_motor_angles(self.read(P.MOTOR_ANGLE, P.N_MOTORS))
        self.last_servo_read_deg = angles
        return angles

    def read_imu(self) -> Imu:
        """Roll, pitch, yaw (deg) from the IMU's three float32 registers."""
        values = [
            P.decode_float(self.read(a, P.FLOAT_LEN)) for a in (P.IMU_ROLL, P.IMU_PITCH, P.IMU_YAW)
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
        address = P.motor_address(motor_id)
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
        self.write(P.ACTION, bytes((P.ACTION_RESET,)))

    def load_motors(self, leg: Any = None) -> None:
        """Power the servos: all (``leg=None``) or one leg (a Leg, name or index)."""
        value = P.LOAD_ALL if leg is None else 0x20 + get_leg(leg).vendor_id
        self.write(P.MOTOR_LOAD, bytes((value,)))

    def unload_motors(self, leg: Any = None) -> None:
        """Let the servos go limp: all (``leg=None``) or one leg. The robot falls!"""
        value = P.UNLOAD_ALL if leg is None else 0x10 + get_leg(leg).vendor_id
        self.write(P.MOTOR_LOAD, bytes((value,)))

    def set_motor_speed(self, speed: int) -> None:
        """Servo speed 1-255 (only for single-servo commands, per the vendor)."""
        if not 1 <= int(speed) <= 255:
            raise SafetyError(f"motor speed {speed} not in [1, 255], nothing sent", "use 1-255")
        self.write(P.MOTOR_SPEED, bytes((int(speed),)))

    # --- stopping -------------------------------------------------------------------------
    def safe_stop(self, confirm_s: float = STOP_CONFIRM_S) -> StopOutcome:
        """Send stop, then stand, and confirm them; never raises. Signals are deferred.

        Then the speed registers and the servo angles are read back, and both are sent
        again while the robot has not confirmed, for at most ``confirm_s``
        (:class:`~dogzilla_gait.deploy.stopping.StopConfirmation`).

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

    def last_commands(self, n: int = 5) -> List[P.Frame]:
        """The last ``n`` write frames sent (read requests left out), oldest first."""
        writes = [s.frame for s in self.sent if s.frame.mode in P.WRITE_MODES]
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
