"""What ``deploy --log``'s reads add to a replay tick on the serial line (pure, no I/O).

Each logged tick reads, after the replay's own sample and heartbeat
(:mod:`dogzilla_gait.deploy.wire.link_budget`), the IMU's three float32 registers (roll, pitch,
yaw: every tick) and the 12-byte servo block (every tick while the whole tick stays within
:data:`MAX_LOGGED_LOAD` of the period, else never). A read of ``n`` bytes costs its request
(8 frame bytes + the count) and its reply (8 + ``n``) at 10 bits a byte, and the vendor's
1 ms gap. A log whose IMU reads do not fit the period is refused before any byte.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict

from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.link_budget import LinkBudget
from dogzilla_gait.errors import SafetyError

IMU_REGISTERS = (registers.IMU_ROLL, registers.IMU_PITCH, registers.IMU_YAW)
# The servo read is added to every tick only while the whole tick stays below this share
# of the period: the robot's own reaction time is not in the budget and needs room.
MAX_LOGGED_LOAD = 0.9


def read_cost_s(n_bytes: int, budget: LinkBudget) -> float:
    """Line time of one read of ``n_bytes``: request out, reply in, the command gap, s."""
    request = len(protocol.encode_read(registers.MOTOR_ANGLE, n_bytes))
    reply = len(protocol.encode_reply(registers.MOTOR_ANGLE, bytes(n_bytes)))
    return (request + reply) * protocol.BITS_PER_BYTE / budget.baudrate + budget.gap_s


@dataclass(frozen=True)
class LogBudget:
    """A tick's line time with the log's reads added to the replay's own.

    Attributes:
        base: the replay's tick (sample and heartbeat).
        imu_s: the three IMU float reads, s.
        servo_s: the 12-byte servo read, s.
        servo_reads: whether each tick reads the servos too.
    """

    base: LinkBudget
    imu_s: float
    servo_s: float
    servo_reads: bool

    @property
    def tick_s(self) -> float:
        """Line time of a logged tick, s."""
        return self.base.tick_s + self.imu_s + (self.servo_s if self.servo_reads else 0.0)

    @property
    def load(self) -> float:
        """Fraction of the period the line is busy."""
        return self.tick_s / self.base.period_s

    def summary(self) -> str:
        """One line for the user."""
        servo = (
            f" + 1 servo read {1000 * self.servo_s:.2f} ms"
            if self.servo_reads
            else f"; servo angles not read (they would take the tick to "
            f"{1000 * (self.tick_s + self.servo_s):.2f} ms, over {100 * MAX_LOGGED_LOAD:.0f} %)"
        )
        return (
            f"with --log: + {len(IMU_REGISTERS)} IMU reads {1000 * self.imu_s:.2f} ms{servo}"
            f" per tick = {1000 * self.tick_s:.2f} ms, {100 * self.load:.1f} % of the period"
        )

    def to_dict(self) -> Dict[str, Any]:
        """The header's record of it."""
        return {
            "period_s": self.base.period_s,
            "tick_s": self.tick_s,
            "replay_tick_s": self.base.tick_s,
            "imu_reads_s": self.imu_s,
            "servo_read_s": self.servo_s,
            "servo_reads": self.servo_reads,
            "baudrate": self.base.baudrate,
        }


def log_budget(base: LinkBudget) -> LogBudget:
    """The logged tick of a replay tick ``base``; SafetyError if its IMU reads do not fit.

    The servo read is added when the tick with it stays within :data:`MAX_LOGGED_LOAD` of
    the period; the IMU reads (every tick) must fit in the period with the replay's tick.
    """
    imu = len(IMU_REGISTERS) * read_cost_s(registers.FLOAT_LEN, base)
    servo = read_cost_s(registers.N_MOTORS, base)
    fits_servo = base.tick_s + imu + servo <= MAX_LOGGED_LOAD * base.period_s
    budget = LogBudget(base, imu, servo, fits_servo)
    if budget.tick_s > base.period_s:
        raise SafetyError(
            f"--log needs {1000 * budget.tick_s:.2f} ms of the line per tick (the replay "
            f"{1000 * base.tick_s:.2f} ms + IMU reads {1000 * imu:.2f} ms) but the sample "
            f"period is {1000 * base.period_s:.1f} ms: nothing was sent",
            f"use --period {budget.tick_s / MAX_LOGGED_LOAD:.3f} or more (or drop --per-byte),"
            " or replay without --log",
        )
    return budget
