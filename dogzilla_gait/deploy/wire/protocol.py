"""The DOGZILLA S1 serial protocol: frames and their incremental parser.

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

The memory table lives in :mod:`~dogzilla_gait.deploy.wire.registers`, the value <-> byte maps
in :mod:`~dogzilla_gait.deploy.wire.bytemaps`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, NamedTuple, Optional, Sequence, Union

import numpy as np

from dogzilla_gait.deploy.wire.bytemaps import (
    decode_leg_positions,
    decode_motor_angles,
)
from dogzilla_gait.deploy.wire.registers import (
    LEG_POS,
    MOTOR_ANGLE,
    N_MOTORS,
    register_name,
)
from dogzilla_gait.policies.kinematics import LEGS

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
