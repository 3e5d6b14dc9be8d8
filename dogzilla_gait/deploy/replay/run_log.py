"""``deploy --log RUN.jsonl``: what a replay sent and what the robot reported, per tick.

The log is JSON lines (:data:`~dogzilla_gait.deploy.log_schemas.RUN_LOG`), one complete
line written and flushed at a time, so a replay stopped anywhere (Ctrl-C, link loss, a
killed process) leaves every line before it readable:

- ``header``: gait file and its SHA-256, speed, period, command, calibration, firmware,
  battery, the start pose (servo angles and IMU read after the stand command), the stand
  command's time, the link budget of a tick and which reads each tick makes;
- ``tick`` (one per sample sent): ``k``, the monotonic send time ``t_s`` and deadline,
  the frames (hex) and their values (``feet_mm`` or ``servo_deg``, (4, 3), LEGS order),
  ``imu`` (roll, pitch, yaw in deg and the request/reply times) and ``servo`` (the 12
  angles read back, deg) when they were read in time, else null;
- ``end``: how it ended (``completed``, or ``reason``: link loss, a signal, an error),
  the stop and stand frames sent on the way out (time, hex) and read counters.
  A log without ``end`` was cut off (the process was killed): its ticks are still valid.

The reads are made after the tick's heartbeat, each one only while it can end
:data:`~dogzilla_gait.deploy.replay.loop.SEND_MARGIN_S` before the next deadline, so they never
delay a sample: a read that got no reply in time is logged as null and counted. What they
cost the line is added to the link budget printed before the replay
(:func:`~dogzilla_gait.deploy.replay.log_budget.log_budget`); a log whose reads do not fit is
refused.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import time
from pathlib import Path
from typing import IO, Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.deploy.log_schemas import RUN_LOG
from dogzilla_gait.deploy.replay.log_budget import IMU_REGISTERS, LogBudget
from dogzilla_gait.deploy.replay.loop import SEND_MARGIN_S
from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.deploy.wire.session import SessionEnded, signal_text
from dogzilla_gait.errors import ArtifactError


def sha256_of(path: str) -> str:
    """SHA-256 (hex) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_log_path(path: str) -> None:
    """Refuse a --log that exists or whose folder does not (before the port is opened)."""
    log = Path(path)
    if log.exists():
        raise ArtifactError(f"{path} exists already", "choose another --log path")
    if not log.parent.is_dir():
        raise ArtifactError(
            f"the folder of --log {path} does not exist", "create it, or log into an existing one"
        )


def run_header(
    driver: Any, request: DeployRequest, plan: Any, battery: int, stand_t: float
) -> Dict[str, Any]:
    """What the log's header says about the run: reads the firmware and the start pose.

    Args:
        driver: the open driver, the robot standing.
        request: what deploy was asked (gait, speed, calibration, ramp, write mode).
        plan: the plan about to be replayed.
        battery: the battery read before the stand command, %.
        stand_t: monotonic time the stand command was sent, s.
    """
    servo = driver.read_motor_angles()
    imu = driver.read_imu()
    return {
        "gait_file": str(request.gait),
        "gait_sha256": sha256_of(request.gait),
        "speed_mps": request.speed_mps,
        "period_s": plan.period_s,
        "ramp_s": request.ramp_s,
        "command": plan.command,
        "write_mode": request.write_mode,
        "per_byte": bool(request.per_byte),
        "calibration": str(request.calibration) if request.calibration else None,
        "calibration_sha256": sha256_of(request.calibration) if request.calibration else None,
        "firmware": driver.read_firmware(),
        "battery_pct": battery,
        "stand_t_s": stand_t,
        "start": {
            "t_s": time.monotonic(),
            "servo_deg": np.round(servo, 4).tolist(),
            "rpy_deg": [round(v, 5) for v in imu],
        },
        "units": {"t": "s, monotonic", "feet": "mm, leg frame", "servo": "deg, LEGS order"},
    }


def sample_values(frames: Sequence[bytes]) -> Dict[str, Any]:
    """The values one sample's frames carry: ``{"feet_mm" | "servo_deg": (4, 3) list}``.

    The frames are one block frame or one frame per byte (``--per-byte``), of LEG_POS or
    MOTOR_ANGLE; the 12 bytes are put back together as the robot's memory holds them.
    """
    block = bytearray(registers.N_MOTORS)
    base = protocol.parse_frames(frames[0])[0].address & 0xF0  # LEG_POS 0x40 or MOTOR_ANGLE 0x50
    for raw in frames:
        frame = protocol.parse_frames(raw)[0]
        start = frame.address - base
        block[start : start + len(frame.data)] = frame.data
    if base == registers.MOTOR_ANGLE:
        return {"servo_deg": np.round(bytemaps.decode_motor_angles(bytes(block)), 4).tolist()}
    return {"feet_mm": np.round(bytemaps.decode_leg_positions(bytes(block)), 4).tolist()}


class RunLog:
    """The JSON-lines file of one logged replay (opened exclusively: never overwritten).

    Args:
        path: the log file; refused if it exists.
        driver: the open driver whose reads the log makes (its ``poll`` and ``sent``).
        frames: every sample's frames, as the replay sends them.
        servo_reads: read the 12 servo angles each tick too.
        clock: monotonic clock, s.
    """

    def __init__(
        self,
        path: str,
        driver: Any,
        frames: List[List[bytes]],
        servo_reads: bool,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        try:
            self._file: IO[str] = open(path, "x", encoding="utf-8")
        except FileExistsError:
            raise ArtifactError(f"{path} exists already", "choose another --log path") from None
        except OSError as exc:
            raise ArtifactError(
                f"cannot create --log {path}: {exc.strerror}",
                "give a file in an existing, writable folder",
            ) from None
        self.path = path
        self.driver = driver
        self.frames = frames
        self.values = [sample_values(f) for f in frames]  # decoded before the clock starts
        self.servo_reads = servo_reads
        self.clock = clock
        self.ticks = 0
        self.imu_reads = 0
        self.servo_reads_ok = 0
        self.missed_reads = 0
        self.last_frame_t = -1.0  # when the last sample's last frame was written
        self._unread: Optional[Tuple[int, float]] = None  # (k, send time) not logged yet

    def write(self, record: Dict[str, Any]) -> None:
        """One complete line, flushed (a stop after it leaves it readable)."""
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()

    def header(self, doc: Dict[str, Any]) -> None:
        """The first line."""
        created = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        self.write(
            dict(
                {"type": "header", "schema_version": RUN_LOG.version, "kind": RUN_LOG.kind},
                created=created,
                **doc,
            )
        )

    def _poll(self, address: int, n: int, until: float) -> Optional[Dict[str, Any]]:
        """One read that ends by ``until`` (None: no room left, or no reply in time)."""
        if until - self.clock() < 2 * protocol.MIN_COMMAND_GAP_S:
            self.missed_reads += 1
            return None
        t_request = self.clock()
        data = self.driver.poll(address, n, until)
        if data is None:
            self.missed_reads += 1
            return None
        return {"t_s": [t_request, self.clock()], "data": bytes(data[:n])}

    def _read_imu(self, until: float) -> Optional[Dict[str, Any]]:
        times: List[float] = []
        values: List[float] = []
        for address in IMU_REGISTERS:
            got = self._poll(address, registers.FLOAT_LEN, until)
            if got is None:
                return None
            times += got["t_s"]
            values.append(round(bytemaps.decode_float(got["data"]), 5))
        self.imu_reads += 1
        return {"t_s": [times[0], times[-1]], "rpy_deg": values}

    def _read_servo(self, until: float) -> Optional[Dict[str, Any]]:
        got = self._poll(registers.MOTOR_ANGLE, registers.N_MOTORS, until)
        if got is None:
            return None
        self.servo_reads_ok += 1
        deg = bytemaps.decode_motor_angles(got["data"])
        return {"t_s": got["t_s"], "deg": np.round(deg, 4).tolist()}

    def sample(self, k: int) -> None:
        """Sample ``k``'s frames were written (the replay's ``on_sample``): if the replay
        stops before its tick, the footer still logs it, without reads."""
        self._unread = (k, self.driver.sent[-len(self.frames[k])].t)
        self.last_frame_t = self.driver.sent[-1].t

    def tick(
        self, k: int, send_t: float, deadline: Optional[float], next_deadline: Optional[float]
    ) -> None:
        """Sample ``k`` was sent at ``send_t``: read what the robot reports, log the tick.

        Called by the replay after the tick's heartbeat, with the next sample's deadline
        (None: no reads, the replay has stopped).
        """
        imu = servo = None
        if next_deadline is not None:
            until = next_deadline - SEND_MARGIN_S
            imu = self._read_imu(until)
            servo = self._read_servo(until) if self.servo_reads else None
        record = {"type": "tick", "k": k, "t_s": send_t, "deadline_s": deadline}
        record.update(self.values[k])
        record.update(frames=[f.hex() for f in self.frames[k]], imu=imu, servo=servo)
        self.write(record)
        self.ticks += 1
        self._unread = None

    def end(self, doc: Dict[str, Any]) -> None:
        """The last line: how the replay ended, and the stop frames sent on the way out.

        A sample sent whose tick the replay did not reach (it stopped in the heartbeat) is
        logged first, without reads.
        """
        if self._unread is not None:
            self.tick(self._unread[0], self._unread[1], None, None)
        after = [
            [
                sent.t,
                protocol.encode_frame(sent.frame.mode, sent.frame.address, sent.frame.data).hex(),
            ]
            for sent in list(self.driver.sent)
            if sent.t > self.last_frame_t and sent.frame.mode in protocol.WRITE_MODES
        ]
        self.write(
            dict(
                {"type": "end"},
                **doc,
                ticks=self.ticks,
                imu_reads=self.imu_reads,
                servo_reads=self.servo_reads_ok,
                missed_reads=self.missed_reads,
                stop_frames=after,
            )
        )

    def close(self) -> None:
        """Close the file."""
        self._file.close()


def logged_replay(
    driver: Any,
    plan: Any,
    path: str,
    header: Dict[str, Any],
    budget: LogBudget,
    replay: Callable[..., Any],
    **replay_kwargs: Any,
) -> Any:
    """Run ``replay(driver, plan, on_tick=..., **replay_kwargs)`` into the log at ``path``.

    The header is written before the first sample, a tick after each sample's reads, and
    the footer on every way out: the replay's report (completed, or why it stopped), a
    signal (:class:`~dogzilla_gait.deploy.wire.session.SessionEnded`, re-raised) or an error
    (re-raised). A replay that sent no sample (refused, or stopped before its first
    deadline) leaves no log: it failed before its work. Deploy's own safety is the
    replay's: stop and stand are sent by it.
    """
    frames = plan.frames(driver.write_mode, driver.per_byte)
    log = RunLog(path, driver, frames, budget.servo_reads)
    try:
        log.header(dict(header, link_budget=budget.to_dict(), planned=plan.n_samples))
        report = None
        try:
            report = replay(driver, plan, on_sample=log.sample, on_tick=log.tick, **replay_kwargs)
        except BaseException as exc:
            stop = driver.last_stop
            log.end(
                {
                    "completed": False,
                    "reason": _exit_reason(exc),
                    "stop_sent": bool(stop is not None and stop.sent),
                    "stop_confirmed": bool(stop is not None and stop.confirmed),
                    "stop_message": stop.message if stop is not None else "",
                }
            )
            raise
        p50, p99, worst = report.jitter_ms()
        log.end(
            {
                "completed": report.completed,
                "reason": report.reason,
                "sent": report.sent,
                "stop_t_s": report.stop_t,
                "stop_sent": report.stop_sent,
                "stop_confirmed": report.stop_confirmed,
                "stop_message": report.stop_message,
                "period_error_ms": {"p50": p50, "p99": p99, "max": worst},
                "heartbeats": report.heartbeats,
            }
        )
        return report
    finally:
        log.close()
        if log.ticks == 0:
            os.unlink(path)


def _exit_reason(exc: BaseException) -> str:
    """How a replay that raised ended, for the footer."""
    if isinstance(exc, SessionEnded):
        return f"stopped by {signal_text(exc.signum)}"
    cause = getattr(exc, "cause", None)
    return f"error: {cause if cause else type(exc).__name__}"
