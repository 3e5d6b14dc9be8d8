"""The virtual DOGZILLA served on a pseudo-terminal, with fault injection.

:class:`PtyEmulator` runs a :class:`~dogzilla_gait.emulator.virtual_robot.VirtualDogzilla`
behind a pty on a background thread: dropped or corrupted bytes, reply delay, silence and
a vanishing port (:class:`Faults`), and a timestamped record of every frame received.
"""

from __future__ import annotations

import json
import math
import os
import select
import threading
import time
import tty
from dataclasses import dataclass
from typing import IO, Any, List, Optional, Tuple

import numpy as np

from dogzilla_gait.deploy.wire import protocol

# Vendor "reset" pose (dogzilla-s1.md), servo degrees, joint order (shoulder, thigh, calf).
from dogzilla_gait.emulator.virtual_robot import IDLE_RESYNC_S, Received, VirtualDogzilla
from dogzilla_gait.errors import ConfigError

# Which bytes the faults hit: those the emulator sends, those it receives, or both.
FAULT_DIRECTIONS = ("replies", "requests", "both")


@dataclass
class Faults:
    """Fault injection of a :class:`PtyEmulator`.

    Attributes:
        drop: fraction of bytes dropped.
        corrupt: fraction of bytes replaced by a random different byte.
        apply_to: ``"replies"`` (bytes the emulator sends), ``"requests"`` (bytes it
            receives) or ``"both"``.
        seed: seed of the fault generator (the same seed, the same faults).
        delay_s: extra delay before every reply.
        silent_after_s: stop answering (and stop applying writes) this long after start.
        silent_file: stop answering while this file exists.
        close_after_s: close the pty this long after start (the port disappears).
    """

    drop: float = 0.0
    corrupt: float = 0.0
    apply_to: str = "replies"
    seed: int = 0
    delay_s: float = 0.0
    silent_after_s: Optional[float] = None
    silent_file: Optional[str] = None
    close_after_s: Optional[float] = None

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"fault {name} = {value} is not a fraction", "use 0-1")
        if self.apply_to not in FAULT_DIRECTIONS:
            raise ConfigError(f"fault apply_to = {self.apply_to!r}", "/".join(FAULT_DIRECTIONS))
        for name in ("delay_s", "silent_after_s", "close_after_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                flag = "--" + name[: -len("_s")].replace("_", "-")
                raise ConfigError(f"{flag} {value} is not a time", f"give {flag} seconds >= 0")


class _FaultInjector:
    def __init__(self, faults: Faults) -> None:
        self.faults = faults
        self.rng = np.random.default_rng(faults.seed)
        self.dropped = 0
        self.corrupted = 0

    def apply(self, data: bytes) -> bytes:
        f = self.faults
        if not data or (f.drop <= 0 and f.corrupt <= 0):
            return data
        u = self.rng.random((len(data), 2))
        out = bytearray()
        for i, byte in enumerate(data):
            if u[i, 0] < f.drop:
                self.dropped += 1
                continue
            if u[i, 1] < f.corrupt:
                self.corrupted += 1
                byte = (byte + int(self.rng.integers(1, 256))) % 256
            out.append(byte)
        return bytes(out)


class PtyEmulator:
    """A :class:`VirtualDogzilla` served on a pseudo-terminal by a background thread.

    Args:
        robot: the virtual robot (a fresh one by default).
        faults: fault injection (none by default).
        record_to: a text stream that receives one JSON line per received frame.

    Use ``with PtyEmulator() as emu:`` and open ``emu.path`` with the driver.
    """

    def __init__(
        self,
        robot: Optional[VirtualDogzilla] = None,
        faults: Optional[Faults] = None,
        record_to: Optional[IO[str]] = None,
    ) -> None:
        self.robot = robot if robot is not None else VirtualDogzilla()
        self.faults = faults if faults is not None else Faults()
        self._inject = _FaultInjector(self.faults)
        self._record_to = record_to
        self._parser = protocol.FrameParser()
        self._lock = threading.Lock()
        self._received: List[Received] = []
        self._outbox: List[Tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._master = -1
        self._slave = -1
        self.path = ""
        self.silent = False  # set True to stop answering (tests, SIGUSR1)
        self.closed = False
        self.replies = 0
        self.overruns = 0
        self.t_start = 0.0
        self.silent_since: Optional[float] = None
        self.closed_at: Optional[float] = None

    # --- life cycle ---------------------------------------------------------------------
    def start(self) -> str:
        """Open the pty and start serving; returns the device path to open."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing, 8-bit clean
        tty.setraw(self._master)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.t_start = time.monotonic()
        self._thread = threading.Thread(target=self._serve, name="dogzilla-emulator", daemon=True)
        self._thread.start()
        return self.path

    def stop(self) -> None:
        """Stop serving and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_fds()

    def close_port(self) -> None:
        """Make the port disappear now (the driver's next read or write fails)."""
        with self._lock:
            self._close_fds()

    def _close_fds(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        if self._master >= 0 and self.closed_at is None:
            self.closed_at = time.monotonic()
        self._master = self._slave = -1
        self.closed = True

    def __enter__(self) -> PtyEmulator:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # --- what happened --------------------------------------------------------------------
    @property
    def received(self) -> List[Received]:
        """Every frame received so far (a copy), oldest first."""
        with self._lock:
            return list(self._received)

    def writes(self, address: Optional[int] = None) -> List[Received]:
        """Received write frames, optionally only those starting at ``address``."""
        return [
            r
            for r in self.received
            if r.frame.mode in protocol.WRITE_MODES
            and (address is None or r.frame.address == address)
        ]

    @property
    def parser_stats(self) -> protocol.ParserStats:
        """What the emulator's parser accepted and dropped."""
        return self._parser.stats

    @property
    def fault_counts(self) -> Tuple[int, int]:
        """(bytes dropped, bytes corrupted) by fault injection."""
        return self._inject.dropped, self._inject.corrupted

    def is_silent(self, now: Optional[float] = None) -> bool:
        """Whether the emulator is not answering at ``now``."""
        now = time.monotonic() if now is None else now
        f = self.faults
        silent = self.silent
        if f.silent_after_s is not None and now - self.t_start >= f.silent_after_s:
            silent = True
        if f.silent_file is not None and os.path.exists(f.silent_file):
            silent = True
        if silent and self.silent_since is None:
            self.silent_since = now
        return silent

    # --- the serving thread ---------------------------------------------------------------
    def _serve(self) -> None:
        last_rx = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            f = self.faults
            if f.close_after_s is not None and now - self.t_start >= f.close_after_s:
                self.close_port()
            master = self._master
            if master < 0:
                return
            due = [t for t, _ in self._outbox]
            timeout = max(0.0, min(due) - now) if due else 0.02
            try:
                readable, _, _ = select.select([master], [], [], timeout)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if readable:
                try:
                    data = os.read(master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError:
                    return
                if data:
                    last_rx = now
                    self._on_bytes(data, now)
            elif self._parser.pending and now - last_rx > IDLE_RESYNC_S:
                for frame in self._parser.resync():
                    self._on_frame(frame, now)
            self._flush_outbox(time.monotonic())
            self.robot.tick()  # a simulated body keeps pace with the clock while idle

    def _on_bytes(self, data: bytes, now: float) -> None:
        if self.faults.apply_to in ("requests", "both"):
            data = self._inject.apply(data)
        for frame in self._parser.feed(data):
            self._on_frame(frame, now)

    def _on_frame(self, frame: protocol.Frame, now: float) -> None:
        silent = self.is_silent(now)
        entry = Received(now, frame, silent)
        with self._lock:
            self._received.append(entry)
        if self._record_to is not None:
            self._record_to.write(
                json.dumps(
                    {
                        "t": now,
                        "mode": frame.mode,
                        "address": frame.address,
                        "data": frame.data.hex(),
                        "silent": silent,
                    }
                )
                + "\n"
            )
            self._record_to.flush()
        if silent:
            return  # a silent robot neither answers nor acts
        reply = self.robot.handle(frame)
        if reply is not None:
            if self.faults.apply_to in ("replies", "both"):
                reply = self._inject.apply(reply)
            self._outbox.append((now + self.faults.delay_s, reply))

    def _flush_outbox(self, now: float) -> None:
        if not self._outbox:
            return
        ready = [item for item in self._outbox if item[0] <= now]
        self._outbox = [item for item in self._outbox if item[0] > now]
        for _, data in ready:
            try:
                os.write(self._master, data)
                self.replies += 1
            except BlockingIOError:
                self.overruns += 1  # nobody reads the port: the bytes are lost, as on a UART
            except OSError:
                return
