"""Stop and stand, confirmed: send them, read back what the robot can tell, send again.

:meth:`dogzilla_gait.deploy.wire.driver.Dogzilla.safe_stop` runs :class:`StopConfirmation` on
every way out. After stop and stand are written, the speed registers VX, VY, VYAW (one
3-byte read of 0x30) and mark time (0x3C) are read back and must be 128, 128, 128 and 0,
and the 12 servo angles are read twice, :data:`SETTLE_READ_S` apart, until they agree near
the stance (:func:`~dogzilla_gait.deploy.wire.frames.stand_settled`). A speed that reads back
non-zero means the stop was lost: both are sent again at once, and again every half of the
budget while the robot has not confirmed. After the budget the outcome says what was and
was not confirmed; it never claims more than was read back.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple, Optional

import numpy as np

from dogzilla_gait.deploy.wire import bytemaps, registers
from dogzilla_gait.deploy.wire.frames import speeds_stopped, stand_settled
from dogzilla_gait.errors import LinkError

STOP_CONFIRM_S = 1.0  # longest time spent confirming stop and stand on the way out
CONFIRM_READ_S = 0.05  # one read-back attempt of a confirmation
SETTLE_READ_S = 0.02  # time between two servo reads that should agree (at rest)
# Confirmation reads of the speed registers without a valid reply before they are given up
# (the firmware may not answer reads of 0x30-0x32: then the servo angles confirm alone).
SPEED_READS_TRIED = 4


class StopOutcome(NamedTuple):
    """What :meth:`~dogzilla_gait.deploy.wire.driver.Dogzilla.safe_stop` achieved.

    Attributes:
        sent: stop and stand were written (at least once).
        message: one line for the user: what was sent and what the robot confirmed.
        confirmed: the robot read back stopped (speed registers) and standing (servo
            angles at rest near the stance).
        attempts: how many times stop + stand were written.
    """

    sent: bool
    message: str
    confirmed: bool = False
    attempts: int = 0


class StopConfirmation:
    """One confirmed stop of a driver.

    Args:
        dog: an open :class:`~dogzilla_gait.deploy.wire.driver.Dogzilla` (its ``stop``,
            ``stand`` and ``poll`` are used).
        confirm_s: time budget, s.
    """

    def __init__(self, dog: Any, confirm_s: float = STOP_CONFIRM_S) -> None:
        self.dog = dog
        self.t_end = time.monotonic() + max(0.0, confirm_s)
        self.resend_every_s = max(confirm_s, 1e-3) / 2.0
        self.attempts = 0
        self.stopped = self.standing = False
        self.speed_reads_unanswered = 0
        self.offset_mm = float("nan")
        self._before: Optional[np.ndarray] = None
        self._next_send = 0.0

    @property
    def _speeds_done(self) -> bool:
        return self.stopped or self.speed_reads_unanswered >= SPEED_READS_TRIED

    def run(self) -> StopOutcome:
        """Send, read back, send again when needed, until confirmed or out of time."""
        while True:
            if time.monotonic() >= self._next_send and not (self.stopped and self.standing):
                try:
                    self._send()
                except LinkError as exc:
                    if not self.attempts:
                        return StopOutcome(False, f"could not send stop/stand: {exc.cause}")
                    return StopOutcome(
                        True, f"stop and stand sent, then the link failed: {exc.cause}"
                    )
            if (self._speeds_done and self.standing) or time.monotonic() >= self.t_end:
                return self.outcome()
            if not self._speeds_done and not self._check_speeds():
                self._next_send = 0.0  # a speed is not zero: the stop was lost, send again
                continue
            if not self.standing:
                self._check_stance()

    def _send(self) -> None:
        self.dog.stop()
        self.dog.stand()
        self.attempts += 1
        self._next_send = time.monotonic() + self.resend_every_s
        self._before = None  # the servos may move again

    def _read(self, address: int, n: int) -> Optional[bytes]:
        until = min(self.t_end, time.monotonic() + CONFIRM_READ_S)
        try:
            data: Optional[bytes] = self.dog.poll(address, n, until)
        except LinkError:
            return None
        return data

    def _check_speeds(self) -> bool:
        """Read VX..VYAW and mark time; False only if a speed read back non-zero."""
        speeds = self._read(registers.VX, 3)
        mark = self._read(registers.MARK_TIME, 1) if speeds is not None else None
        if speeds is None or mark is None:
            self.speed_reads_unanswered += 1
            return True
        self.stopped = speeds_stopped(speeds, mark[0])
        return self.stopped

    def _check_stance(self) -> None:
        """One servo read; standing once two successive reads agree near the stance."""
        angles = self._read(registers.MOTOR_ANGLE, registers.N_MOTORS)
        if angles is not None:
            after = bytemaps.decode_motor_angles(angles)
            if self._before is not None:
                self.standing, self.offset_mm = stand_settled(
                    self._before, after, calibration=getattr(self.dog, "calibration", None)
                )
            self._before = after
        time.sleep(max(0.0, min(SETTLE_READ_S, self.t_end - time.monotonic())))

    def outcome(self) -> StopOutcome:
        """What was sent and what the robot confirmed, truthfully."""
        times = "" if self.attempts == 1 else f" ({self.attempts} times)"
        if self.stopped and self.standing:
            return StopOutcome(
                True,
                f"stop and stand sent{times}; the robot confirmed: speeds 0, feet at rest "
                f"{self.offset_mm:.1f} mm from the stance",
                True,
                self.attempts,
            )
        missing = []
        if not self.stopped:
            why = "no reply" if self.speed_reads_unanswered else "a speed not zero"
            missing.append(f"speeds not read back as 0 ({why})")
        if not self.standing:
            known = self.offset_mm == self.offset_mm  # not NaN: two reads came back
            where = f", {self.offset_mm:.1f} mm from the stance" if known else ""
            missing.append(f"feet not read back at rest near the stance{where}")
        return StopOutcome(
            True,
            f"stop and stand sent{times}; the robot did NOT confirm: " + "; ".join(missing),
            False,
            self.attempts,
        )
