"""What one replay tick costs on the serial line, checked before any byte (pure, no I/O).

A tick is one sample period. In it the replay writes the motion frames of one sample (one
LEG_POS or MOTOR_ANGLE block frame, or twelve one-byte frames with ``per_byte``) and makes
two heartbeat reads (:data:`HEARTBEAT_REGISTER`: request out, reply in), one right after
the sample and one half a period later, so a robot that falls silent is noticed within
one period of its last reply (:mod:`dogzilla_gait.deploy.replay.loop`). At 115200 baud
8N1 a byte takes 10 bit times (start, 8 data, stop), and the vendor asks for at least
1 ms between two commands, so a tick of ``n`` commands of ``b_out`` bytes out and ``b_in``
bytes in holds the line for

    t_tick = (b_out + b_in) * 10 / baud + n * 1 ms

(the reply follows its request, so in and out add up; the robot's own reaction time is
not known and not counted). A plan whose tick does not fit its period cannot keep its
schedule and is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.errors import SafetyError

HEARTBEAT_REGISTER = registers.BATTERY  # one byte, harmless to read, answered by every firmware
HEARTBEAT_LEN = 1
# The replay's rule: a read after the sample and one at the half period. With one read
# per period a silence that begins just after a reply is only seen at the end of the
# next period's read, up to two periods later; with a read every half period, each
# ending before the next begins, it is seen within one period.
HEARTBEATS_PER_TICK = 2


@dataclass(frozen=True)
class LinkBudget:
    """The serial line's load of one replay tick.

    Attributes:
        period_s: the sample period (one tick), s.
        motion_frames: frames that carry one sample.
        motion_bytes: their bytes, all out.
        heartbeat_reads: heartbeat reads per tick.
        heartbeat_out: bytes of those read requests.
        heartbeat_in: bytes of their replies.
        baudrate: line speed, bit/s.
        gap_s: pause after each command, s.
    """

    period_s: float
    motion_frames: int
    motion_bytes: int
    heartbeat_reads: int
    heartbeat_out: int
    heartbeat_in: int
    baudrate: int = protocol.BAUDRATE
    gap_s: float = protocol.MIN_COMMAND_GAP_S

    @property
    def bytes_out(self) -> int:
        """Bytes the Pi sends per tick."""
        return self.motion_bytes + self.heartbeat_out

    @property
    def bytes_in(self) -> int:
        """Bytes the robot sends per tick."""
        return self.heartbeat_in

    @property
    def commands(self) -> int:
        """Frames the Pi sends per tick, each followed by the vendor's gap."""
        return self.motion_frames + self.heartbeat_reads

    def _wire_s(self, n_bytes: int) -> float:
        return n_bytes * protocol.BITS_PER_BYTE / self.baudrate

    @property
    def tick_s(self) -> float:
        """Time the tick holds the line: bytes out and in, and a gap after each command, s."""
        return self._wire_s(self.bytes_out + self.bytes_in) + self.commands * self.gap_s

    @property
    def heartbeat_s(self) -> float:
        """The heartbeat's share of :attr:`tick_s`, s."""
        wire = self._wire_s(self.heartbeat_out + self.heartbeat_in)
        return wire + self.heartbeat_reads * self.gap_s

    @property
    def load(self) -> float:
        """Fraction of the period the line is busy (1 or more: the tick does not fit)."""
        return self.tick_s / self.period_s

    @property
    def heartbeat_load(self) -> float:
        """Fraction of the period the heartbeat takes."""
        return self.heartbeat_s / self.period_s

    @property
    def heartbeat_reads_per_s(self) -> float:
        """Heartbeat reads per second."""
        return self.heartbeat_reads / self.period_s

    @property
    def fits(self) -> bool:
        """Whether a tick fits its period."""
        return self.tick_s <= self.period_s

    def summary(self) -> str:
        """One line for the user."""
        return (
            f"link per {self.period_s * 1000:.1f} ms tick at {self.baudrate} baud: "
            f"{self.bytes_out} bytes out ({self.motion_frames} motion frame"
            f"{'s' if self.motion_frames != 1 else ''} {self.motion_bytes} B + "
            f"{self.heartbeat_reads} heartbeat read"
            f"{'s' if self.heartbeat_reads != 1 else ''} {self.heartbeat_out} B), "
            f"{self.bytes_in} bytes in; {self.tick_s * 1000:.2f} ms on the wire with the "
            f"{self.gap_s * 1000:g} ms gaps = {100 * self.load:.1f} % of the period "
            f"(heartbeat {100 * self.heartbeat_load:.1f} %, "
            f"{self.heartbeat_reads_per_s:.1f} reads/s)"
        )


def tick_budget(
    sample_frames: Sequence[bytes],
    period_s: float,
    heartbeat_reads: int = HEARTBEATS_PER_TICK,
    baudrate: int = protocol.BAUDRATE,
    gap_s: float = protocol.MIN_COMMAND_GAP_S,
) -> LinkBudget:
    """The line's load of a tick that sends ``sample_frames`` and ``heartbeat_reads`` reads.

    Args:
        sample_frames: the frames of one sample, as built for the wire.
        period_s: the sample period, s.
        heartbeat_reads: heartbeat reads per tick (0 without link supervision).
        baudrate: line speed, bit/s.
        gap_s: pause after each command, s (vendor: at least 1 ms).
    """
    request = len(protocol.encode_read(HEARTBEAT_REGISTER, HEARTBEAT_LEN))
    reply = len(protocol.encode_reply(HEARTBEAT_REGISTER, bytes(HEARTBEAT_LEN)))
    return LinkBudget(
        period_s=float(period_s),
        motion_frames=len(sample_frames),
        motion_bytes=sum(len(f) for f in sample_frames),
        heartbeat_reads=int(heartbeat_reads),
        heartbeat_out=heartbeat_reads * request,
        heartbeat_in=heartbeat_reads * reply,
        baudrate=int(baudrate),
        gap_s=float(gap_s),
    )


def require_fits(budget: LinkBudget) -> None:
    """Raise SafetyError (nothing sent) if a tick does not fit its period."""
    if budget.fits:
        return
    fix = f"use a sample period of at least {budget.tick_s * 1000:.1f} ms (--period)"
    if budget.motion_frames > 1:
        fix = f"send each sample as one block frame (drop --per-byte), or {fix}"
    raise SafetyError(
        f"one tick needs {budget.tick_s * 1000:.2f} ms of the line but the sample period is "
        f"{budget.period_s * 1000:.1f} ms ({budget.bytes_out} bytes out, {budget.bytes_in} in "
        f"at {budget.baudrate} baud, {budget.commands} commands 1 ms apart): the replay "
        "cannot keep its schedule, nothing was sent",
        fix,
    )
