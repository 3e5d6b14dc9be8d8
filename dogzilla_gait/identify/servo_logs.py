"""The logs of ``calibrate --stand | --floor`` as the servo fit replays them.

:func:`load_servo_logs` reads one or more sessions into :class:`Window` segments (angles
in joint rad, actuator order, read-backs at the centre of their byte's bin, read times
at the middle of request and reply) and refuses, in one line, logs of the wrong schema,
truncated ones, logs of both modes and read-backs that never moved.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from dogzilla_gait.deploy.log_schemas import SERVO_LOG, SERVO_MODES
from dogzilla_gait.deploy.wire import bytemaps
from dogzilla_gait.envs import constants as consts
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.identify.kinematics import log_path, servo_bytes_from_deg
from dogzilla_gait.identify.logs import log_records
from dogzilla_gait.policies.calibration_data import DEFAULT_KINEMATICS, Kinematics
from dogzilla_gait.policies.kinematics import JOINT_NAMES, joint_to_servo, servo_to_joint

PathLike = Union[str, Path]
MIN_MOVE_BYTES = 4  # a joint kind whose read-backs span fewer bytes than this never moved
# Width of a read-back byte's bin in joint rad, per actuator (joint = offset + sign x
# servo angle, so a servo byte step is the same step of the joint).
BIN_RAD = np.tile(np.radians([scale.step for scale in bytemaps.MOTOR_SCALES]), consts.NUM_LEGS)


@dataclass(frozen=True)
class Window:
    """One logged segment, as the replay needs it (angles in joint rad, actuator order).

    Attributes:
        source: the log file; segment: its index there; kind: step, sine or chirp.
        cmd_t: ``(m,)`` monotonic send times, s; cmd_q: ``(m, 12)`` commands.
        prior_q: ``(12,)`` the command in force before the segment.
        read_t: ``(r,)`` read times (middle of request and reply), s.
        read_q: ``(r, 12)`` read-backs (centre of their byte's bin).
        start_q: ``(12,)`` the read-back just before the segment (its initial state).
    """

    source: str
    segment: int
    kind: str
    cmd_t: np.ndarray
    cmd_q: np.ndarray
    prior_q: np.ndarray
    read_t: np.ndarray
    read_q: np.ndarray
    start_q: np.ndarray

    @property
    def t0(self) -> float:
        """Start of the replay: the segment's first command, s."""
        return float(self.cmd_t[0])


@dataclass
class ServoLogs:
    """The segments of one or more servo sessions of the same mode."""

    mode: str
    windows: List[Window]
    sources: Tuple[str, ...]
    firmware: Tuple[str, ...]
    motor_speed: Tuple[Any, ...] = ()


def _joint_rad(servo_deg: np.ndarray, kin: Kinematics) -> np.ndarray:
    """Servo deg ``(..., 4, 3)`` to joint rad ``(..., 12)`` in actuator order."""
    q = servo_to_joint(np.asarray(servo_deg, dtype=float), kin)
    return q.reshape(q.shape[:-2] + (consts.NUM_ACTUATORS,))


def quantise_rad(q_rad: np.ndarray, kin: Kinematics) -> np.ndarray:
    """Joint angles ``(..., 12)`` as the robot reports them: its servo angle rounded down
    to a MOTOR_ANGLE byte, read back as the centre of that byte's bin."""
    shape = q_rad.shape
    servo = joint_to_servo(q_rad.reshape(shape[:-1] + (consts.NUM_LEGS, 3)), kin)
    raw = servo_bytes_from_deg(servo)
    decoded = np.empty_like(servo)
    for j, scale in enumerate(bytemaps.MOTOR_SCALES):
        decoded[..., j] = scale.to_values(raw[..., j])
    return servo_to_joint(decoded, kin).reshape(shape)


def _records(log: Path) -> List[Dict[str, Any]]:
    """The records of a servo log, checked: header first, schema, kind, an end record."""
    records = []
    for number, where, record in log_records(log):
        if number == 1:
            if record.get("type") != "header" or record.get("schema_version") != SERVO_LOG.version:
                raise ArtifactError(
                    f"{where}: not a calibration log of schema version {SERVO_LOG.version}",
                    "record it again with this version of dogzilla-gait calibrate",
                )
            if record.get("kind") != SERVO_LOG.kind or record.get("mode") not in SERVO_MODES:
                raise ArtifactError(
                    f"{where}: a {record.get('kind')!r} log, not a servo one",
                    "give the folders of calibrate --stand or --floor",
                )
        records.append(record)
    if not records or records[-1].get("type") != "end":
        raise ArtifactError(f"{log} is truncated (no end record)", "record the session again")
    return records


def _window(
    source: str,
    segment: int,
    kind: str,
    cmds: List[Tuple[float, np.ndarray]],
    reads: List[Tuple[float, np.ndarray]],
    prior: Optional[np.ndarray],
    before: Optional[np.ndarray],
) -> Optional[Window]:
    if not cmds or not reads or prior is None or before is None:
        return None
    return Window(
        source,
        segment,
        kind,
        np.array([c[0] for c in cmds]),
        np.array([c[1] for c in cmds]),
        prior,
        np.array([r[0] for r in reads]),
        np.array([r[1] for r in reads]),
        before,
    )


def load_servo_logs(paths: Sequence[PathLike], kin: Kinematics = DEFAULT_KINEMATICS) -> ServoLogs:
    """Read the segments of servo logs (folders calibrate wrote, or ``servos.jsonl`` files).

    Raises:
        ArtifactError: a missing, unfinished, truncated or wrong-schema log, a bad record,
            logs of both modes, read-backs that never move; one line naming the file.
    """
    windows: List[Window] = []
    sources, firmware, speeds, modes = [], [], [], set()
    for path in paths:
        log = log_path(path, SERVO_LOG.file_name, "--stand or --floor")
        records = _records(log)
        head = records[0]
        modes.add(head["mode"])
        sources.append(str(log))
        firmware.append(str(head.get("firmware", "")))
        speeds.append(head.get("motor_speed"))
        kinds = [s.get("kind", "?") for s in head.get("plan", {}).get("segments", [])]
        current, cmds, reads = -1, [], []  # type: ignore[var-annotated]
        prior = before = None
        last_cmd = last_read = None
        for number, record in enumerate(records[1:-1], start=2):
            kind = record.get("type")
            if kind not in ("cmd", "read"):
                continue
            try:
                seg = int(record["seg"])
                deg = bytemaps.decode_motor_angles(bytes.fromhex(record["bytes"]))
                t = (
                    float(record["t_s"])
                    if kind == "cmd"
                    else 0.5 * (float(record["request_t_s"]) + float(record["reply_t_s"]))
                )
            except (KeyError, ValueError, TypeError):
                raise ArtifactError(
                    f"{log}:{number}: a {kind} record without its bytes or times",
                    "record the session again",
                ) from None
            q = _joint_rad(deg, kin)
            if seg != current:
                w = _window(str(log), current, _kind(kinds, current), cmds, reads, prior, before)
                if w is not None and current >= 0:
                    windows.append(w)
                current, cmds, reads = seg, [], []
                prior, before = last_cmd, last_read
            (cmds if kind == "cmd" else reads).append((t, q))
            if kind == "cmd":
                last_cmd = q
            else:
                last_read = q
        w = _window(str(log), current, _kind(kinds, current), cmds, reads, prior, before)
        if w is not None and current >= 0:
            windows.append(w)
    if len(modes) > 1:
        raise ArtifactError(
            f"the logs mix modes {sorted(modes)}", "fit --stand and --floor sessions separately"
        )
    if len(windows) < 2:
        raise ArtifactError(
            f"the logs hold {len(windows)} segment(s), the fit needs 2 or more",
            "run dogzilla-gait calibrate --stand (or --floor) with its default plan",
        )
    logs = ServoLogs(modes.pop(), windows, tuple(sources), tuple(firmware), tuple(speeds))
    check_moved(logs, kin)
    return logs


def _kind(kinds: Sequence[str], index: int) -> str:
    return kinds[index] if 0 <= index < len(kinds) else "?"


def check_moved(logs: ServoLogs, kin: Kinematics = DEFAULT_KINEMATICS) -> None:
    """Refuse logs where some joint kind's read-backs never moved (servos not following).

    Raises:
        ArtifactError: a joint kind whose read-backs span fewer than MIN_MOVE_BYTES bytes
            on every leg while its commands moved.
    """
    reads = np.concatenate([w.read_q for w in logs.windows])
    cmds = np.concatenate([w.cmd_q for w in logs.windows])

    def span_bytes(q: np.ndarray) -> np.ndarray:
        servo = joint_to_servo(q.reshape(-1, consts.NUM_LEGS, 3), kin)
        raw = servo_bytes_from_deg(servo)
        return (raw.max(axis=0) - raw.min(axis=0)).max(axis=0)  # (3,) best leg per kind

    read_span, cmd_span = span_bytes(reads), span_bytes(cmds)
    for j, name in enumerate(JOINT_NAMES):
        if cmd_span[j] >= MIN_MOVE_BYTES and read_span[j] < MIN_MOVE_BYTES:
            raise ArtifactError(
                f"the {name} read-backs never moved ({int(read_span[j])} byte steps) while "
                f"its commands spanned {int(cmd_span[j])}",
                "check that the servos are powered and the robot follows motor-angle writes, "
                "then record again",
            )
