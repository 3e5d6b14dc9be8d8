"""A steered gait on the robot: the stream's samples on a fixed schedule, the IMU yaw as the
link's heartbeat, stop and stand on every way out.

Every tick (one sample period) :func:`run_steered` sends the stream's next target at the
tick's absolute deadline (checked: LEG_LIMIT by the frame builder, and the servo step from
the target sent before, the first from the pose read back), then makes the replay's two
heartbeat reads, right after the sample and at the half period, of the IMU yaw register
(``IMU_YAW``, a float32) instead of the battery (:class:`YawWatch`; every
``battery_every``-th read is the battery, for ``drive``'s status line). The yaw read last
is handed to the run (``observe``) and decides the next cycle's heading correction.
Silence, a garbled link, a paused deploy end the run as they end a replay (the replay's
watchdog, link watch and :func:`~dogzilla_gait.deploy.replay.loop.stop_at_the_end`).

The tick costs :func:`steered_tick_budget`: one LEG_POS frame (20 B) and two yaw reads
(9 B out, 12 B in each): 62 B on the wire and three 1 ms gaps, 8.38 ms, 41.9 % of a
20 ms tick (the battery heartbeat's tick: 7.86 ms; the yaw costs 0.52 ms more).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.replay.loop import (
    CONFIRM_S,
    ENDS_EARLY,
    GARBLED_TIMEOUT_S,
    HEARTBEATS_PER_TICK,
    ReplayReport,
    _LinkWatch,
    _wait_for,
    _Watchdog,
    default_link_timeout,
    ended_early,
    stop_at_the_end,
)
from dogzilla_gait.deploy.steering.stream import SteeredStream
from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.deploy.wire.frames import (
    feet_of_servo_deg,
    leg_position_frames,
)
from dogzilla_gait.deploy.wire.halt import Halt, checked_step
from dogzilla_gait.deploy.wire.link_budget import LinkBudget, require_fits
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.kinematics import servo_to_joint

YAW_REGISTER, YAW_LEN = registers.IMU_YAW, registers.FLOAT_LEN
START_READS = 3  # tries of the yaw read before the schedule starts


def steered_tick_budget(
    sample_frames: Sequence[bytes], period_s: float, baudrate: int = protocol.BAUDRATE
) -> LinkBudget:
    """The line's load of one steered tick: the sample and two yaw reads (module doc)."""
    request = len(protocol.encode_read(YAW_REGISTER, YAW_LEN))
    reply = len(protocol.encode_reply(YAW_REGISTER, bytes(YAW_LEN)))
    return LinkBudget(
        period_s=float(period_s),
        motion_frames=len(sample_frames),
        motion_bytes=sum(len(f) for f in sample_frames),
        heartbeat_reads=HEARTBEATS_PER_TICK,
        heartbeat_out=HEARTBEATS_PER_TICK * request,
        heartbeat_in=HEARTBEATS_PER_TICK * reply,
        baudrate=int(baudrate),
    )


@dataclass
class SteeredReport(ReplayReport):
    """A replay's report, and the heading's course.

    Attributes:
        yaw_deg: every yaw read, deg.
        battery_pct: the battery read last, % (None: not read).
        corrections_radps: the heading correction of every cycle, rad/s.
        errors_deg: the heading error at every cycle boundary, deg.
    """

    yaw_deg: List[float] = field(default_factory=list)
    battery_pct: Optional[int] = None
    corrections_radps: List[float] = field(default_factory=list)
    errors_deg: List[float] = field(default_factory=list)

    def summary(self) -> str:
        """The replay's lines, and the heading's."""
        lines = [super().summary()]
        if self.yaw_deg:
            lines.append(
                f"yaw read {len(self.yaw_deg)} times: from {self.yaw_deg[0]:+.1f} to "
                f"{self.yaw_deg[-1]:+.1f} deg"
            )
        if self.errors_deg:
            c = np.asarray(self.corrections_radps)
            lines.append(
                f"heading hold over {len(self.errors_deg)} cycles: last error "
                f"{self.errors_deg[-1]:+.1f} deg, |correction| max {np.abs(c).max():.2f} rad/s"
            )
        return "\n".join(lines)


class YawWatch(_LinkWatch):
    """The replay's link watch whose heartbeat reads the IMU yaw (and now and then the
    battery, with ``battery_every``)."""

    def __init__(self, *args: Any, battery_every: int = 0) -> None:
        super().__init__(*args)
        self.battery_every = battery_every
        self.yaw_deg: Optional[float] = None  # the last yaw read, until taken
        self.reads = 0

    def beat(self, until: float) -> bool:
        self.report.heartbeats += 1
        self.reads += 1
        battery = self.battery_every > 0 and self.reads % self.battery_every == 0
        address, n = (registers.BATTERY, 1) if battery else (YAW_REGISTER, YAW_LEN)
        window_s = max(until - self.clock(), 0.0)
        data = self.driver.poll(address, n, until, window_s)
        if data is None:
            self.report.heartbeat_failures += 1
            return False
        self.last_ok = self.report.last_reply_t = self.clock()
        report = self.report
        assert isinstance(report, SteeredReport)
        if battery:
            report.battery_pct = int(data[0])
        else:
            self.yaw_deg = bytemaps.decode_float(data)
            report.yaw_deg.append(self.yaw_deg)
        return True


@dataclass
class SteeredRun:
    """What :func:`run_steered` plays: the stream and who is told each yaw read.

    Attributes:
        stream: the samples.
        observe: called with every yaw read (deg) and None after a tick without one.
        calibration: this robot's geometry (None: the assumed one).
        on_tick: called after every tick with (sample index, report): ``drive``'s keys
            and status line.
        battery_every: every this many heartbeat reads one is of the battery (0: none).
        planned: samples expected (0: not known in advance).
        notes: called at the end with the report, to add what the run kept.
    """

    stream: SteeredStream
    observe: Callable[[Optional[float]], None]
    calibration: Optional[Calibration] = None
    on_tick: Optional[Callable[[int, SteeredReport], None]] = None
    battery_every: int = 0
    planned: int = 0
    notes: Optional[Callable[[SteeredReport], None]] = None


def run_steered(
    driver: Dogzilla,
    run: SteeredRun,
    *,
    link_timeout_s: Optional[float] = None,
    garbled_timeout_s: float = GARBLED_TIMEOUT_S,
    lead_s: float = 0.02,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> SteeredReport:
    """Play the run on the robot (module doc); stop and stand on every way out.

    Returns:
        The report (``completed`` False when the link was lost or deploy was paused).
        SessionEnded propagates after stop and stand were sent.

    Raises:
        SafetyError: the tick does not fit its period (nothing sent); or, after stop and
            stand were sent, a target that breaks a limit.
    """
    period = run.stream.dt
    report = SteeredReport(planned=run.planned, period_s=period)
    timeout = default_link_timeout(period) if link_timeout_s is None else float(link_timeout_s)
    confirm_s = min(CONFIRM_S, period / 4.0)
    watch = YawWatch(
        driver, report, timeout, confirm_s, garbled_timeout_s, clock,
        battery_every=run.battery_every,
    )  # fmt: skip
    previous = _start_pose(driver, run.calibration)
    halt: Optional[SafetyError] = None
    retries0 = driver.stats.retries
    try:
        for _ in range(START_READS):  # the heading to hold, before the first sample
            if watch.beat(clock() + garbled_timeout_s):
                break
        run.observe(watch.yaw_deg)
        watch.yaw_deg = None
        dog = _Watchdog(clock, period, watch.resume)
        _ticks(driver, run, watch, dog, previous, lead_s, clock, sleep, report)
        report.completed = True
    except Halt as exc:
        halt = exc.error
        report.reason = exc.error.cause
    except ENDS_EARLY as exc:
        ended_early(report, exc)
    finally:
        stop_at_the_end(driver, report, clock, retries0)
        if run.notes is not None:
            run.notes(report)
    if halt is not None:
        raise SafetyError(
            f"the steered gait stopped after {report.sent} samples: {halt.cause}; "
            f"{report.stop_message}",
            halt.fix,
        )
    return report


def _ticks(
    driver: Dogzilla,
    run: SteeredRun,
    watch: YawWatch,
    dog: _Watchdog,
    previous: Optional[Tuple[np.ndarray, np.ndarray]],
    lead_s: float,
    clock: Callable[[], float],
    sleep: Callable[[float], None],
    report: SteeredReport,
) -> None:
    """Every sample on its deadline, its two heartbeat reads after it."""
    period = run.stream.dt
    t0 = clock() + lead_s
    k = 0
    while True:
        try:
            sample = run.stream.next_sample()
            if sample is None:
                return
            frames = leg_position_frames(sample[0], driver.write_mode, driver.per_byte)
            if k == 0:
                require_fits(steered_tick_budget(frames, period, driver.baudrate))
        except SafetyError as exc:
            raise Halt(exc) from None
        previous = _check_step(frames, previous, run.calibration, period, k)
        deadline = t0 + k * period
        _wait_for(deadline, watch, dog, sleep)
        report.send_times.append(driver.write_frames(frames))
        report.deadlines.append(deadline)
        report.sent = k + 1
        watch.beat_until(deadline, period, dog)
        half = deadline + period / 2.0
        _wait_for(half, watch, dog, sleep)
        watch.beat_until(half, period, dog)
        run.observe(watch.yaw_deg)
        watch.yaw_deg = None
        if run.on_tick is not None:
            run.on_tick(k, report)
        k += 1


def _start_pose(
    driver: Dogzilla, calibration: Optional[Calibration]
) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    start = driver.last_servo_read_deg
    if start is None:
        return None
    servo = np.asarray(start, dtype=float)
    return servo_to_joint(servo, calibration)[None], feet_of_servo_deg(servo, calibration)[None]


def _check_step(
    frames: List[bytes],
    previous: Optional[Tuple[np.ndarray, np.ndarray]],
    calibration: Optional[Calibration],
    period_s: float,
    k: int,
) -> Tuple[np.ndarray, np.ndarray]:
    """The servo step from the target sent last to these bytes (decoded), or Halt."""
    fix = "ramp in from the stance read back (--ramp 1), or a smaller change"
    return checked_step(frames, previous, calibration, period_s, k, fix)
