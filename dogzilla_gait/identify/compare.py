"""A logged replay on the robot against the same commands replayed in the MuJoCo model.

:func:`read_run_log` reads a ``deploy --log`` file (:mod:`dogzilla_gait.deploy.replay.run_log`)
and refuses one it cannot trust. :func:`simulate_run` sends exactly the logged frames,
at their logged monotonic send times, to the emulator's own robot
(:class:`~dogzilla_gait.emulator.virtual_robot.VirtualDogzilla`: the same firmware IK of foot
commands, servo clipping and stand) on the MuJoCo body of ``emulate --sim``
(:class:`~dogzilla_gait.envs.emulated_body.SimBody`, built for the calibration given),
on a clock that is the log's own: the stand command at its time after the model stood
still for :data:`PREROLL_S`, every sample, the stop and stand frames of the way out; it
reads the IMU and the servo angles where the robot was read (the middle of each read's
request and reply, the servo angles through the same byte encoding).
:func:`compare_run` turns both into the side-by-side numbers: roll and pitch traces (RMSE
of the difference, peaks), joint tracking (RMSE per joint kind), and with the distance the
user measured, real speed against simulated speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from dogzilla_gait.deploy.log_schemas import RUN_LOG
from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla
from dogzilla_gait.envs.emulated_body import SimBody
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.identify.logs import log_records
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.kinematics import JOINT_NAMES

PREROLL_S = 1.0  # the model stands still this long before the logged stand command
AFTER_S = 0.5  # simulated after the last stop frame: where the robot came to rest
AGAIN = "record the run again with dogzilla-gait deploy ... --log RUN.jsonl"
HEADER_KEYS = ("stand_t_s", "start")  # what the replay in the model starts from
START_KEYS = ("t_s", "servo_deg")
TICK_KEYS = ("k", "t_s", "frames", "imu")


@dataclass
class RunLog:
    """The contents of a ``deploy --log`` file.

    Attributes:
        path: the file.
        header: its header record.
        ticks: the tick records, in order.
        end: the footer (None: the run was cut off, the process killed).
    """

    path: Path
    header: Dict[str, Any]
    ticks: List[Dict[str, Any]]
    end: Optional[Dict[str, Any]]

    @property
    def how_it_ended(self) -> str:
        """One line: completed, stopped early (why), or cut off."""
        if self.end is None:
            return (
                f"cut off after tick {self.ticks[-1]['k']} (no end record: the process was killed)"
            )
        if self.end.get("completed"):
            return "completed"
        return f"stopped early: {self.end.get('reason') or 'no reason given'}"

    def stop_frames(self) -> List[Tuple[float, bytes]]:
        """The stop and stand frames sent on the way out, (time, bytes)."""
        if self.end is None:
            return []
        return [(float(t), bytes.fromhex(h)) for t, h in self.end.get("stop_frames", [])]


def read_run_log(path: Path) -> RunLog:
    """Read and check a ``deploy --log`` file.

    Raises:
        ArtifactError: missing, cut off mid-line, not a run log (kind), another schema
            version, no tick, or ticks without any IMU read-back.
    """
    if not path.is_file():
        raise ArtifactError(f"{path} does not exist", "give the file deploy --log wrote")
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        lines = text.count("\n") + 1
        raise ArtifactError(
            f"{path}:{lines} is cut off mid-record (the process was killed while writing it)",
            "delete that last line to compare the ticks before it, or " + AGAIN,
        )
    records = list(log_records(path, AGAIN))
    if not records:
        raise ArtifactError(f"{path} is empty", AGAIN)
    _, where, header = records[0]
    if header.get("type") != "header" or header.get("kind") != RUN_LOG.kind:
        raise ArtifactError(
            f"{where} is not the header of a deploy --log run log (kind "
            f"{header.get('kind')!r}, expected {RUN_LOG.kind!r})",
            "give the file deploy --log wrote (calibrate logs go to dogzilla-gait fit)",
        )
    if header.get("schema_version") != RUN_LOG.version:
        raise ArtifactError(
            f"{path} has run-log schema version {header.get('schema_version')!r}, this "
            f"dogzilla-gait reads version {RUN_LOG.version}",
            "compare it with the dogzilla-gait version that recorded it, or " + AGAIN,
        )
    start = header.get("start") if isinstance(header.get("start"), dict) else {}
    missing = [k for k in HEADER_KEYS if k not in header]
    missing += [f"start.{k}" for k in START_KEYS if k not in start]
    if missing:
        raise ArtifactError(f"{where}: the header has no {', '.join(missing)}", AGAIN)
    for _, at, record in records[1:]:
        if record.get("type") == "tick" and not all(k in record for k in TICK_KEYS):
            lacking = ", ".join(k for k in TICK_KEYS if k not in record)
            raise ArtifactError(f"{at}: a tick without {lacking}", AGAIN)
    ticks = [r for _, _, r in records if r.get("type") == "tick"]
    ends = [r for _, _, r in records if r.get("type") == "end"]
    if not ticks:
        ended = ends[0].get("reason", "") if ends else "no end record"
        raise ArtifactError(
            f"{path} has no ticks: the replay stopped before its first sample ({ended})",
            "fix what stopped it, then " + AGAIN,
        )
    if not any(t.get("imu") for t in ticks):
        raise ArtifactError(
            f"{path}: no tick has an IMU read-back (every read got no reply in time)",
            "check the link (or replay at a longer --period), then " + AGAIN,
        )
    return RunLog(path, header, ticks, ends[0] if ends else None)


@dataclass
class SimTrace:
    """What the model did under the logged commands, at the logged read times.

    Attributes:
        imu_t: ``(N,)`` times of the IMU reads (s, the log's clock); ``imu_rpy_deg``:
            ``(N, 3)`` the model's roll, pitch, yaw there.
        servo_t: ``(M,)`` times of the servo reads; ``servo_deg``: ``(M, 4, 3)`` the
            model's servo angles there, through the read-back's byte encoding.
        x_start_m, x_end_m: base x at the first sample and at rest after the stop (m).
        summary: the body's own summary (falls, instabilities, ...).
    """

    imu_t: np.ndarray
    imu_rpy_deg: np.ndarray
    servo_t: np.ndarray
    servo_deg: np.ndarray
    start_servo_deg: np.ndarray
    x_start_m: float
    x_end_m: float
    summary: Dict[str, Any]


def _mid(times: List[float]) -> float:
    return 0.5 * (float(times[0]) + float(times[-1]))


def simulate_run(run: RunLog, calibration: Optional[Calibration] = None) -> SimTrace:
    """Replay the logged frames at their times in the model (see the module docstring)."""
    head = run.header
    mode = int(head.get("write_mode", protocol.MODE_WRITE))
    stand_t = float(head["stand_t_s"])
    now = [stand_t - PREROLL_S]
    # Physics that never gives up or skips: the log's clock, not the wall's, sets the pace.
    body = SimBody(max_catchup_s=1e9, max_step_wall_s=1e9, calibration=calibration)
    robot = VirtualDogzilla(body, clock=lambda: now[0])

    def at(t: float) -> None:
        now[0] = max(now[0], float(t))

    def send(t: float, frame: bytes) -> None:
        at(t)
        for parsed in protocol.parse_frames(frame):
            robot.handle(parsed)

    send(stand_t, protocol.encode_write(registers.STAND, b"\x01", mode))
    at(float(head["start"]["t_s"]))
    start = robot.read(registers.MOTOR_ANGLE, registers.N_MOTORS)
    imu_t, rpy, servo_t, servo = [], [], [], []
    x_start = None
    for tick in run.ticks:
        for frame in tick["frames"]:
            send(float(tick["t_s"]), bytes.fromhex(frame))
        if x_start is None:
            x_start = float(body.base_position_m()[0])
        if tick.get("imu"):
            t = _mid(tick["imu"]["t_s"])
            at(t)
            imu_t.append(t)
            rpy.append(body.imu_deg(now[0]))
        if tick.get("servo"):
            t = _mid(tick["servo"]["t_s"])
            at(t)
            servo_t.append(t)
            servo.append(
                bytemaps.decode_motor_angles(robot.read(registers.MOTOR_ANGLE, registers.N_MOTORS))
            )
    for t, frame in run.stop_frames():
        send(t, frame)
    at(now[0] + AFTER_S)
    robot.tick()
    return SimTrace(
        imu_t=np.asarray(imu_t),
        imu_rpy_deg=np.asarray(rpy, dtype=float).reshape(-1, 3),
        servo_t=np.asarray(servo_t),
        servo_deg=np.asarray(servo, dtype=float).reshape(-1, 4, 3),
        start_servo_deg=bytemaps.decode_motor_angles(start),
        x_start_m=float(x_start if x_start is not None else 0.0),
        x_end_m=float(body.base_position_m()[0]),
        summary=body.summary(),
    )


def _rmse(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if a.size else float("nan")


def _peak(a: np.ndarray) -> float:
    return float(np.max(np.abs(a))) if a.size else float("nan")


def robot_traces(run: RunLog) -> Dict[str, np.ndarray]:
    """The robot's read-backs: ``imu_t``, ``imu_rpy_deg`` (N, 3), ``servo_t``, ``servo_deg``."""
    imu = [t["imu"] for t in run.ticks if t.get("imu")]
    servo = [t["servo"] for t in run.ticks if t.get("servo")]
    return {
        "imu_t": np.array([_mid(r["t_s"]) for r in imu]),
        "imu_rpy_deg": np.array([r["rpy_deg"] for r in imu], dtype=float).reshape(-1, 3),
        "servo_t": np.array([_mid(r["t_s"]) for r in servo]),
        "servo_deg": np.array([r["deg"] for r in servo], dtype=float).reshape(-1, 4, 3),
    }


def compare_run(run: RunLog, sim: SimTrace, distance_m: Optional[float] = None) -> Dict[str, Any]:
    """The side-by-side numbers of a run and its simulated replay (plain values, for JSON).

    Roll and pitch: each trace's peak |angle| and the RMSE of robot minus model at the
    IMU read times (deg). Joints: RMSE and peak of the servo read-back minus the model's,
    per joint kind over the four legs (deg). Speed: the model's base x from the first
    sample to rest after the stop, over the time from the first to the last sample; with
    ``distance_m`` (the robot's walk measured with a tape) the robot's speed alike.
    """
    real = robot_traces(run)
    attitude: Dict[str, Any] = {}
    for i, name in enumerate(("roll", "pitch", "yaw")):
        r, s = real["imu_rpy_deg"][:, i], sim.imu_rpy_deg[:, i]
        attitude[name] = {
            "rmse_deg": _rmse(r - s),
            "robot_peak_deg": _peak(r),
            "model_peak_deg": _peak(s),
        }
    joints: Dict[str, Any] = {}
    if real["servo_deg"].size:
        diff = real["servo_deg"] - sim.servo_deg
        for j, name in enumerate(JOINT_NAMES):
            joints[name] = {
                "rmse_deg": _rmse(diff[:, :, j]),
                "peak_error_deg": _peak(diff[:, :, j]),
            }
        joints["all"] = {"rmse_deg": _rmse(diff), "peak_error_deg": _peak(diff)}
    t = np.array([float(tick["t_s"]) for tick in run.ticks])
    duration = float(t[-1] - t[0])
    sim_distance = sim.x_end_m - sim.x_start_m
    speed: Dict[str, Any] = {
        "duration_s": duration,
        "model_distance_m": sim_distance,
        "model_speed_mps": sim_distance / duration if duration > 0 else float("nan"),
        "robot_distance_m": distance_m,
        "robot_speed_mps": None,
        "robot_over_model": None,
    }
    if distance_m is not None and duration > 0:
        speed["robot_speed_mps"] = distance_m / duration
        if sim_distance != 0:
            speed["robot_over_model"] = distance_m / sim_distance
    start = np.asarray(run.header["start"]["servo_deg"], dtype=float)
    return {
        "log": str(run.path),
        "gait_file": run.header.get("gait_file"),
        "period_s": run.header.get("period_s"),
        "ended": run.how_it_ended,
        "ticks": len(run.ticks),
        "imu_reads": int(real["imu_t"].size),
        "servo_reads": int(real["servo_t"].size),
        "attitude": attitude,
        "joints": joints,
        "speed": speed,
        "start_pose_error_deg": _peak(start - sim.start_servo_deg),
        "model": {
            "falls": sim.summary["falls"],
            "instabilities": sim.summary["instabilities"],
            "max_tilt_deg": sim.summary["max_tilt_deg"],
        },
    }
