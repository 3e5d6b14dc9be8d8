"""Run a planned replay on the robot: a fixed schedule, link supervision, stop and stand.

:func:`run_replay` sends sample k of a :class:`~dogzilla_gait.deploy.replay.plan.ReplayPlan` at
the absolute deadline ``t0 + k * period`` on the monotonic clock (never ``sleep(period)``,
so errors do not accumulate), and keeps a heartbeat: a battery read right after the
sample's frames and another at the half period (the cost of a tick:
:mod:`dogzilla_gait.deploy.wire.link_budget`). When the robot has sent nothing for 0.9 of a
period (a short confirmation read included), has sent only garbage for half a second,
or the port fails, the replay stops at once, and its last frames are stop and stand
(when the link still takes writes). The report gives the timing jitter (p50/p99/max
period error).

Time as a watchdog sees it: the loop never waits longer than a period between two looks
at the clock, so a larger gap means this process did not run (SIGSTOP, Ctrl-Z, CPU
starvation). A gap over two periods restarts the link budgets (the robot is not blamed
for our absence); a gap over :data:`PAUSE_PERIODS` periods (at least :data:`PAUSE_MIN_S`)
ends the replay with "deploy was paused for X s", since the robot held one pose meanwhile
and the missed samples cannot be caught up without a jump.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Tuple

import numpy as np

from dogzilla_gait.deploy.replay.plan import ReplayPlan, require_safe
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.deploy.wire.frames import continuity_violations, feet_of_servo_deg, sent_targets
from dogzilla_gait.deploy.wire.link_budget import (
    HEARTBEAT_LEN,
    HEARTBEAT_REGISTER,
    HEARTBEATS_PER_TICK,
    require_fits,
    tick_budget,
)
from dogzilla_gait.errors import LinkError, SafetyError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.kinematics import servo_to_joint

SEND_MARGIN_S = 0.002  # a heartbeat ends this long before the next deadline
# A silent robot is stopped for by this fraction of a period after its last byte; the
# last tenth is left for this process's own lateness (see _LinkWatch.beat_until).
LINK_LOSS_PERIODS = 0.9
# ... but never sooner than this after it: a Pi (or a PC running the emulator) that is
# busy elsewhere answers tens of ms late now and then, and a false stop mid-gait is a
# hazard too. At 34 ms this tolerates replies 83 ms later than usual instead of 8 ms.
MIN_LINK_TIMEOUT_S = 0.1
CONFIRM_S = 0.005  # the last read before declaring a silent robot (between samples)
MIN_BEAT_S = 0.001  # a heartbeat read needs at least this long before its end
GARBLED_TIMEOUT_S = 0.5  # longest time without a valid reply (the vendor's read timeout)
STALL_PERIODS = 2.0  # a gap between two looks at the clock this long: we stalled
PAUSE_PERIODS = 8.0  # ... and this long (at least PAUSE_MIN_S): we were paused, stop
PAUSE_MIN_S = 0.5


@dataclass
class ReplayReport:
    """What a replay did.

    Attributes:
        planned: samples in the plan.
        sent: samples sent.
        period_s: the schedule's period.
        send_times: monotonic times (s) at which each sample's first frame was written.
        deadlines: their scheduled times.
        completed: True if every sample was sent.
        reason: why the replay stopped early ("" if it completed).
        paused: the replay stopped because this process was paused (``reason`` says how
            long), not because of the link.
        stop_sent: whether stop and stand were written at the end.
        stop_confirmed: whether the robot read back stopped and standing.
        stop_message: what happened to stop/stand.
        stop_t: monotonic time of the stop (s).
        last_reply_t: monotonic time of the last valid heartbeat reply (s).
        heartbeats, heartbeat_retries, heartbeat_failures: heartbeat reads.
    """

    planned: int
    period_s: float
    sent: int = 0
    send_times: List[float] = field(default_factory=list)
    deadlines: List[float] = field(default_factory=list)
    completed: bool = False
    reason: str = ""
    paused: bool = False
    stop_sent: bool = False
    stop_confirmed: bool = False
    stop_message: str = ""
    stop_t: float = 0.0
    last_reply_t: float = 0.0
    heartbeats: int = 0
    heartbeat_retries: int = 0
    heartbeat_failures: int = 0

    def period_errors_s(self) -> np.ndarray:
        """|actual - scheduled| interval between consecutive sends, s."""
        t = np.asarray(self.send_times)
        if t.size < 2:
            return np.zeros(0)
        return np.abs(np.diff(t) - self.period_s)

    def lateness_s(self) -> np.ndarray:
        """Send time minus deadline of every sample, s."""
        return np.asarray(self.send_times) - np.asarray(self.deadlines)

    def jitter_ms(self) -> Tuple[float, float, float]:
        """(p50, p99, max) of the period error, ms."""
        return jitter_stats_ms(self.period_errors_s())

    def summary(self) -> str:
        """A few lines for the user."""
        p50, p99, worst = self.jitter_ms()
        late = self.lateness_s()
        lines = [
            f"sent {self.sent}/{self.planned} samples every {self.period_s * 1000:.1f} ms"
            + ("" if self.completed else f"; stopped early: {self.reason}"),
            f"period error p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {worst:.3f} ms; "
            f"latest send {1000 * float(late.max()) if late.size else 0.0:.3f} ms after deadline",
            f"heartbeat reads {self.heartbeats} ({self.heartbeat_retries} retries, "
            f"{self.heartbeat_failures} without reply)",
            self.stop_message,
        ]
        return "\n".join(lines)


def jitter_stats_ms(errors_s: np.ndarray) -> Tuple[float, float, float]:
    """(p50, p99, max) of absolute period errors given in s, returned in ms."""
    e = np.abs(np.asarray(errors_s, dtype=float)) * 1000.0
    if e.size == 0:
        return (0.0, 0.0, 0.0)
    return (float(np.percentile(e, 50)), float(np.percentile(e, 99)), float(e.max()))


class _LinkLost(Exception):
    pass


class _Paused(Exception):
    pass


class _Watchdog:
    """This process's own view of time: stalls and pauses between two looks at the clock.

    Args:
        clock: monotonic clock, s.
        period_s: the replay's period.
        on_stall: called with the time the process resumed after a stall.
    """

    def __init__(
        self, clock: Callable[[], float], period_s: float, on_stall: Callable[[float], None]
    ) -> None:
        self.clock = clock
        self.stall_s = STALL_PERIODS * period_s
        self.pause_s = max(PAUSE_MIN_S, PAUSE_PERIODS * period_s)
        self.on_stall = on_stall
        self.last_t = clock()

    def now(self) -> float:
        """The time now; raises _Paused after a gap longer than the pause limit."""
        now = self.clock()
        gap, self.last_t = now - self.last_t, now
        if gap > self.pause_s:
            raise _Paused(
                f"deploy was paused for {gap:.1f} s (SIGSTOP or CPU starvation); the robot "
                "held its last pose meanwhile"
            )
        if gap > self.stall_s:
            self.on_stall(now)
        return now


class _LinkWatch:
    """Link supervision of one replay: the heartbeat reads and the verdicts on silence.

    The robot speaks only when asked, so the link is heard from twice per period, by a
    read after each sample and one at the half period (:meth:`beat_until`). The robot is
    *silent* when no byte at all has come back for ``timeout_s`` (0.9 of a period less
    ``confirm_s``) and a read got nothing (or, between samples, a confirmation read of
    ``confirm_s`` got nothing); corrupted replies are bytes, so a noisy link is not
    silent, but one that has given no valid reply for ``garbled_timeout_s`` is lost too.

    Args:
        driver: the open driver.
        report: the report whose heartbeat counters this updates.
        timeout_s: silence budget, s.
        confirm_s: length of a confirmation read between samples, s.
        garbled_timeout_s: longest time without a valid reply, s.
        clock: monotonic clock, s.
    """

    def __init__(
        self,
        driver: Dogzilla,
        report: ReplayReport,
        timeout_s: float,
        confirm_s: float,
        garbled_timeout_s: float,
        clock: Callable[[], float],
    ) -> None:
        self.driver = driver
        self.report = report
        self.timeout_s = timeout_s
        self.confirm_s = confirm_s
        self.garbled_timeout_s = garbled_timeout_s
        self.clock = clock
        self.last_ok = clock()
        self.resumed_t = self.last_ok  # budgets count from here after a stall of ours

    def resume(self, now: float) -> None:
        """This process stalled until ``now``: the robot's silence counts from here."""
        self.resumed_t = now

    @property
    def alive_t(self) -> float:
        """The last sign of life: a valid reply, any byte at all, or our own return."""
        return max(self.last_ok, self.driver.last_rx_t, self.resumed_t)

    @property
    def silent_t(self) -> float:
        """When the silence budget runs out (a confirmation read is due then), s."""
        return self.alive_t + self.timeout_s

    def _require_alive(self, now: float) -> None:
        valid = max(self.last_ok, self.resumed_t)
        if now - valid > self.garbled_timeout_s:
            raise _LinkLost(
                f"no valid reply from the robot for {1000 * (now - valid):.0f} ms, "
                "only corrupted ones (garbled link)"
            )

    def check(self, now: float) -> bool:
        """Raise _LinkLost if the robot is gone; True if a read was made (time passed)."""
        self._require_alive(now)
        alive = self.alive_t
        if now - alive <= self.timeout_s:
            return False
        rx_before = self.driver.last_rx_t
        if self.beat(self.clock() + self.confirm_s):
            return True
        if self.driver.last_rx_t > rx_before:
            return True  # bytes came back: noisy, not silent
        raise _LinkLost(f"no reply from the robot for {1000 * (self.clock() - alive):.0f} ms")

    def beat_until(self, start: float, period: float, dog: _Watchdog) -> None:
        """One scheduled heartbeat read of the half period that begins at ``start``.

        The read waits for its reply until the next half period (less
        :data:`SEND_MARGIN_S`), or until the silence budget runs out if that is sooner.
        When it got nothing and nothing at all came for ``timeout_s`` (this process's own
        stalls aside, which ``dog`` sees first), the robot is silent (_LinkLost).

        Why a silence is found within one period P (at the default budget, for P of
        at least 0.117 s; below that the budget's 0.1 s floor rules): a read ends at the
        latest when the budget ``timeout_s = 0.9 P - c`` runs out (c = ``confirm_s``),
        and between reads the wait wakes then and makes a confirmation read of c; so the
        stop begins by ``0.9 P`` after the last byte, a tenth of the period left for this
        process's own lateness. While the robot answers, bytes come every half period
        plus the change of its reply latency, and bytes that arrive after their read's
        end are counted when the next read begins (the driver notes the waiting bytes
        before it flushes them): a robot is only called silent if its replies come more
        than ``timeout_s - P / 2`` later than usual.
        """
        self.beat_by(start + period / 2.0 - SEND_MARGIN_S, dog)

    def beat_by(self, end: float, dog: _Watchdog) -> None:
        """One heartbeat read that ends by ``end`` or when the silence budget runs out.

        _LinkLost when it got nothing and nothing at all came for ``timeout_s`` (see
        :meth:`beat_until`, the replay's schedule of these reads).
        """
        until = min(end, self.silent_t)
        if until - dog.now() < MIN_BEAT_S:
            return  # no room for a read: the next look at the clock decides
        rx_before = self.driver.last_rx_t
        answered = self.beat(until)
        now = dog.now()
        self._require_alive(now)
        if answered or self.driver.last_rx_t > rx_before:
            return  # an answer, or bytes at all (noisy, not silent)
        alive = self.alive_t
        if now - alive > self.timeout_s - MIN_BEAT_S:  # the read ended with the budget
            raise _LinkLost(f"no reply from the robot for {1000 * (now - alive):.0f} ms")

    def beat(self, until: float) -> bool:
        """One heartbeat read, ending by ``until``; True if the robot answered."""
        self.report.heartbeats += 1
        # one request for the whole window: a retry would flush a reply that is only late
        # (a corrupted reply is still retried at once)
        window_s = max(until - self.clock(), 0.0)
        if self.driver.poll(HEARTBEAT_REGISTER, HEARTBEAT_LEN, until, window_s) is not None:
            self.last_ok = self.report.last_reply_t = self.clock()
            return True
        self.report.heartbeat_failures += 1
        return False


def _wait_for(
    deadline: float,
    watch: Optional[_LinkWatch],
    dog: _Watchdog,
    sleep: Callable[[float], None],
) -> None:
    """Until ``deadline``: supervise the link (a read only when it fell silent), sleep.

    A deadline that has come is kept first: the read after the sample is the next look at
    the link, so waking up late never adds a confirmation read before the send.
    """
    while True:
        now = dog.now()
        if now >= deadline:
            return
        if watch is not None and watch.check(now):
            continue
        wake = deadline if watch is None else min(deadline, watch.silent_t + 1e-4)
        sleep(max(0.0, wake - now))


def default_link_timeout(period_s: float) -> float:
    """The silence budget when none is given, s: ``0.9 P - c`` (c the confirmation read),
    at least :data:`MIN_LINK_TIMEOUT_S`; a silent robot is stopped for within
    ``max(0.9 P, MIN_LINK_TIMEOUT_S + c)`` of its last byte."""
    confirm_s = min(CONFIRM_S, period_s / 4.0)
    return max(LINK_LOSS_PERIODS * period_s - confirm_s, MIN_LINK_TIMEOUT_S)


def run_replay(
    driver: Dogzilla,
    plan: ReplayPlan,
    *,
    link_timeout_s: Optional[float] = None,
    garbled_timeout_s: float = GARBLED_TIMEOUT_S,
    heartbeat: bool = True,
    lead_s: float = 0.02,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_sample: Optional[Callable[[int], None]] = None,
    on_tick: Optional[Callable[[int, float, float, float], None]] = None,
) -> ReplayReport:
    """Stream the plan on an absolute schedule; stop and stand on every way out.

    Link supervision (with ``heartbeat``): two battery reads per period, one right after
    the sample and one at the half period. The robot counts as *silent* when a read got
    nothing and no byte at all has come back for ``link_timeout_s`` (a stall of this
    process is not blamed on the robot); corrupted replies are bytes, so a noisy link is
    not silent, but one that has given no valid reply for ``garbled_timeout_s`` is lost
    too. With the defaults a silent robot is stopped for at most 0.9 of a period (and
    0.105 s at short periods: :func:`default_link_timeout`) after its last byte
    (:meth:`_LinkWatch.beat_until`).

    Args:
        driver: an open driver.
        plan: a plan that passed :func:`require_safe` (checked again here).
        link_timeout_s: silence budget (default :func:`default_link_timeout`: 0.9 of a
            period less a 5 ms confirmation read, at least 0.1 s; the stop comes up to
            that read later).
        garbled_timeout_s: longest time without a valid reply, s.
        heartbeat: supervise the link (two reads per sample period).
        lead_s: time from the call to the first deadline.
        clock: monotonic clock (s).
        sleep: sleep function (s).
        on_sample: called with k after sample k was sent.
        on_tick: called after sample k's heartbeat with (k, its send time, its deadline,
            the next deadline), to use the rest of the tick (``deploy --log``'s reads).

    Returns:
        The report; ``completed`` is False when the link was lost (``reason`` says why).
        :class:`~dogzilla_gait.deploy.wire.session.SessionEnded` (a KeyboardInterrupt: SIGHUP,
        SIGINT, SIGQUIT, SIGTERM) propagates after stop and stand were sent.

    Raises:
        SafetyError: the plan, or the bytes it would send, break a limit, take a step the
            servos cannot follow (from the servo angles last read back, when known), or
            need more of the line per tick than one period, before any byte.
    """
    frames = _checked_frames(driver, plan, heartbeat)
    period = plan.period_s
    confirm_s = min(CONFIRM_S, period / 4.0)
    timeout = default_link_timeout(period) if link_timeout_s is None else float(link_timeout_s)
    report = ReplayReport(planned=plan.n_samples, period_s=period)
    t0 = clock() + lead_s
    watch = None
    if heartbeat:
        watch = _LinkWatch(driver, report, timeout, confirm_s, garbled_timeout_s, clock)
        watch.resume(t0)  # the robot is asked from the first sample on: silence counts from it
    dog = _Watchdog(clock, period, watch.resume if watch is not None else lambda now: None)
    retries0 = driver.stats.retries
    try:
        _stream_samples(driver, plan, frames, t0, watch, dog, sleep, on_sample, on_tick, report)
        report.completed = True
    except ENDS_EARLY as exc:
        ended_early(report, exc)
    finally:
        stop_at_the_end(driver, report, clock, retries0)
    return report


def _checked_frames(driver: Dogzilla, plan: ReplayPlan, heartbeat: bool) -> List[List[bytes]]:
    """The plan's frames, encoded before the clock starts, once every limit is checked."""
    require_safe(plan)
    frames = plan.frames(driver.write_mode, driver.per_byte)
    _require_followable(frames, plan.period_s, driver.last_servo_read_deg, plan.calibration)
    if frames:
        beats = HEARTBEATS_PER_TICK if heartbeat else 0
        require_fits(tick_budget(frames[0], plan.period_s, beats, driver.baudrate))
    return frames


def _stream_samples(
    driver: Dogzilla,
    plan: ReplayPlan,
    frames: List[List[bytes]],
    t0: float,
    watch: Optional[_LinkWatch],
    dog: _Watchdog,
    sleep: Callable[[float], None],
    on_sample: Optional[Callable[[int], None]],
    on_tick: Optional[Callable[[int, float, float, float], None]],
    report: ReplayReport,
) -> None:
    """Every sample on its deadline, with a heartbeat after it and at the half period."""
    period = plan.period_s
    for k in range(plan.n_samples):
        deadline = t0 + k * period
        _wait_for(deadline, watch, dog, sleep)
        report.send_times.append(driver.write_frames(frames[k]))
        report.deadlines.append(deadline)
        report.sent = k + 1
        if on_sample is not None:
            on_sample(k)
        if watch is not None and k + 1 < plan.n_samples:
            watch.beat_until(deadline, period, dog)
        if on_tick is not None:  # the run log's reads, after the heartbeat's
            on_tick(k, report.send_times[-1], deadline, deadline + period)
        if watch is not None and k + 1 < plan.n_samples:
            half = deadline + period / 2.0
            _wait_for(half, watch, dog, sleep)
            watch.beat_until(half, period, dog)


# What ends a real-time loop on the robot early without being an error of the caller's.
ENDS_EARLY = (_Paused, _LinkLost, LinkError)


def ended_early(report: ReplayReport, exc: BaseException) -> None:
    """Say in ``report`` why the loop ended early (one of :data:`ENDS_EARLY`)."""
    report.reason = exc.cause if isinstance(exc, LinkError) else str(exc)
    report.paused = isinstance(exc, _Paused)


def stop_at_the_end(
    driver: Dogzilla, report: ReplayReport, clock: Callable[[], float], retries0: int
) -> None:
    """Every way out of a loop on the robot: stop and stand, and what came of them."""
    report.heartbeat_retries = driver.stats.retries - retries0
    report.stop_t = clock()
    outcome = driver.safe_stop()
    report.stop_sent, report.stop_confirmed = outcome.sent, outcome.confirmed
    report.stop_message = outcome.message


def _require_followable(
    frames: List[List[bytes]],
    period_s: float,
    start_servo_deg: Optional[np.ndarray],
    calibration: Optional[Calibration] = None,
) -> None:
    """Continuity of what is actually sent: the bytes of every sample, decoded, from the
    pose the robot was last read in (when known) on; SafetyError before any byte."""
    joints, feet = sent_targets(frames, calibration)
    first = 0
    if start_servo_deg is not None:
        start = np.asarray(start_servo_deg, dtype=float)[None]
        joints = np.concatenate([servo_to_joint(start, calibration), joints])
        feet = np.concatenate([feet_of_servo_deg(start, calibration), feet])
        first = -1
    problems = continuity_violations(joints, feet, period_s, first_sample=first)
    if problems:
        raise SafetyError(
            "the frames of the replay jump further than the servos can follow, nothing was "
            f"sent: {'; '.join(problems)} (sample -1 is the pose read back)",
            "replay with a ramp (--ramp 1) from the stance read back, or a slower gait",
        )
