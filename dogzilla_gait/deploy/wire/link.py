"""The serial link to the DOGZILLA S1: framed bytes over a port, paced, locked, retried.

:class:`SerialLink` is the thin transport under :class:`~dogzilla_gait.deploy.wire.driver.Dogzilla`
(which adds the typed commands, their limit checks and the ways out). The port is opened
with :func:`serial.serial_for_url`, so a device path (``/dev/ttyAMA0``), ``loop://``,
``socket://host:port`` and ``spy://PORT?file=log.txt`` all work.

- every read has a timeout and bounded retries, and all traffic is serialised by a lock
  (interleaved reads corrupt each other on the robot); commands are at least
  ``min_interval_s`` (1 ms, the vendor's advice) apart;
- a device path is used by one program at a time: a UUCP lock file and an exclusive
  (``flock``) open (:mod:`dogzilla_gait.deploy.wire.portlock`); a second link on the port is
  refused before it sends a byte, with the holder named;
- a reply is parsed by its LEN, not by the count asked for (one project saw a real S1
  answer 15 bytes for 12).
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Deque, Dict, List, NamedTuple, Optional, Tuple, Type

from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.portlock import (
    PortLock,
    busy_error,
    describe,
    flock_holder,
    is_device_path,
)
from dogzilla_gait.errors import LinkError

DEFAULT_PORT = "/dev/ttyAMA0"
DEFAULT_BAUDRATE = protocol.BAUDRATE
DEFAULT_TIMEOUT_S = 0.5  # the vendor library's read timeout
DEFAULT_RETRIES = 3
DEFAULT_BAD_REPLY_RETRIES = 20
MIN_INTERVAL_S = protocol.MIN_COMMAND_GAP_S
POLL_S = 0.001  # serial read granularity inside a read's own deadline
# Longest reply this driver asks for is 24 bytes (raw IMU); allow for replies that carry
# more than asked (one project saw 15 for 12) but reject absurd LENs at once.
MAX_REPLY_LEN = protocol.FRAME_OVERHEAD + 40
REPLY_GRACE_S = 0.003  # wait this much beyond the bytes still due of a long reply


class SentFrame(NamedTuple):
    """A frame the driver wrote, with its monotonic send time (s)."""

    t: float
    frame: protocol.Frame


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


class SerialLink:
    """Framed register reads and writes over one serial port.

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
        min_interval_s: least time between two commands.
        lock_dir: directory of the port's lock file (default ``$DOGZILLA_LOCK_DIR`` or
            /var/lock; device paths only).
        log_size: how many sent frames :attr:`sent` keeps.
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
        write_mode: int = protocol.MODE_WRITE,
        min_interval_s: float = MIN_INTERVAL_S,
        lock_dir: Optional[str] = None,
        log_size: int = 512,
        serial_factory: Optional[Callable[..., Any]] = None,
    ) -> None:
        if write_mode not in protocol.WRITE_MODES:
            raise ValueError(f"write_mode must be 0x01 or 0x00, got {write_mode!r}")
        if timeout_s <= 0 or retries < 0:
            raise ValueError("timeout_s must be > 0 and retries >= 0")
        self.port = port
        self.baudrate = baudrate
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.bad_reply_retries = int(bad_reply_retries)
        self.write_mode = write_mode
        self.min_interval_s = float(min_interval_s)
        self.lock: Optional[PortLock] = None
        self._lock_dir = lock_dir
        self.stats = DriverStats()
        self.last_rx_t = -1.0  # monotonic time of the last byte received (any byte)
        self.sent: Deque[SentFrame] = collections.deque(maxlen=log_size)
        self._parser = protocol.FrameParser(max_frame_len=MAX_REPLY_LEN)
        self._lock = threading.RLock()
        self._last_command_t = -1.0
        self._in_write = False  # a frame is being written: a signal handler must wait
        self._ser: Any = None
        self._open(serial_factory)

    def _commanded(self) -> None:
        """Called before every write command (a subclass forgets what it may move)."""

    def _frame_done(self) -> None:
        """Called after every whole frame written (a subclass raises a deferred signal)."""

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
        """Close the port (no stop is sent: Dogzilla's context manager and ``safe_stop`` do)."""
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
        """Write one frame; returns its send time (:attr:`_in_write` is set meanwhile)."""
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
        self.sent.append(SentFrame(t, protocol.parse_frames(frame)[0]))
        self._frame_done()
        return t

    # --- raw register access ------------------------------------------------------------
    def write(self, address: int, data: bytes) -> float:
        """Write bytes to consecutive registers from ``address`` (no limit check: raw).

        Returns:
            The monotonic time the frame was handed to the port.
        """
        frame = protocol.encode_write(address, data, self.write_mode)
        with self._lock:
            self._commanded()
            t = self._send(frame)
            self.stats.writes += 1
            return t

    def write_frames(self, frames: List[bytes]) -> float:
        """Send pre-built write frames in order; returns the first frame's send time.

        The frames come from the builders of :mod:`~dogzilla_gait.deploy.wire.frames`, which
        check the limits.
        """
        with self._lock:
            self._commanded()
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
            f"{self.port}: read of {registers.register_name(address)} (0x{address:02X}, {n} bytes) "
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
        request = protocol.encode_read(address, n)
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
        expected = n + protocol.FRAME_OVERHEAD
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
                if frame.mode != protocol.MODE_REPLY or frame.address != address:
                    # An echo (loop://) or a stale reply: not evidence of corruption.
                    received -= len(frame.data) + protocol.FRAME_OVERHEAD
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
                extra = (MAX_REPLY_LEN - expected) * protocol.BITS_PER_BYTE / self.baudrate
                give_up = min(end, time.monotonic() + REPLY_GRACE_S + extra)
