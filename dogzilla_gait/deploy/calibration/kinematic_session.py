"""``dogzilla-gait calibrate``: log a session the robot's calibration is fitted to.

``--kinematics`` (this module): pairs of foot commands and servo angles. ``--stand`` and
``--floor`` (:mod:`~dogzilla_gait.deploy.calibration.servo_session`): servo commands and their
read-backs, for the servo dynamics. Both share the confirmation, the log's ``.part``
file and the driver's stop and stand on every way out.

The firmware does its own inverse kinematics for foot-position writes (LEG_POS, 0x40-0x4B)
and reports the servo angles it chose (MOTOR_ANGLE, 0x50-0x5B). On a robot lifted onto a
stand (legs free, nothing in their way) those pairs across the workspace identify the
firmware's segment lengths and each joint's servo zero (``dogzilla-gait fit``).

The session, robot side (Python 3.8, numpy + pyserial, the deploy driver):

1. :func:`plan_kinematics` lays a grid of foot positions inside LEG_LIMIT (each leg its
   own, shifted by a fraction of a step), in serpentine order, and the ramps between them
   (no step longer than ``step_mm``); every sample is checked against LEG_LIMIT before
   the port is opened;
2. the user confirms that the robot is lifted (a prompt, or ``--yes``);
3. :func:`run_kinematics`: stand, then ramp to each pose, hold it until the servo
   read-back is the same ``settle_reads`` times in a row, and log the pair. It ramps back
   to the stance at the end; the driver sends stop and stand on every way out (an error,
   Ctrl-C, SIGTERM).

The log (JSON lines, :data:`~dogzilla_gait.deploy.log_schemas.KINEMATICS_LOG`): a
``header`` record (firmware, battery, the plan, the limits), one ``pose`` record per pose
(the foot command as asked and as the wire carries it, the read-back in degrees and raw
bytes, monotonic send and receive times, whether it settled, the IMU's roll, pitch,
yaw), and an ``end`` record. It is written to a ``.part`` file and renamed when the
session completes, so a log that exists is a whole one.
"""

from __future__ import annotations

import datetime
import json
import time
from dataclasses import dataclass
from typing import IO, Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from dogzilla_gait.deploy.calibration.servo_session import (
    check_ranges,
)
from dogzilla_gait.deploy.wire import bytemaps, registers
from dogzilla_gait.errors import ParameterError, SafetyError
from dogzilla_gait.policies.calibration_data import STANCE_MM
from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM, LEG_NAMES

GRID_MARGIN_MM = 2.0  # keep the grid this far inside LEG_LIMIT (byte saturation at the edge)
DEFAULT_GRID = (4, 3, 4)  # points along x, y, z
DEFAULT_STEP_MM = 3.0
DEFAULT_STEP_PERIOD_S = 0.02
DEFAULT_SETTLE_READS = 3
DEFAULT_SETTLE_POLL_S = 0.05
DEFAULT_SETTLE_TIMEOUT_S = 2.0
DEFAULT_MIN_BATTERY = 20  # %, as deploy


@dataclass(frozen=True)
class KinematicPlan:
    """Everything a kinematic calibration sends, computed before the port is opened.

    Attributes:
        poses_mm: ``(N, 4, 3)`` foot positions to hold (leg frame, mm, LEGS order).
        ramps_mm: one ``(k, 4, 3)`` array per pose: the ramp samples from the previous
            pose (the stance for the first) up to and including the pose.
        back_mm: ``(k, 4, 3)`` the ramp from the last pose back to the stance.
        step_period_s: time between ramp samples, s.
        settle_reads: identical read-backs in a row that count as settled.
        settle_poll_s: time between read-backs while settling, s.
        settle_timeout_s: longest hold of one pose, s.
    """

    poses_mm: np.ndarray
    ramps_mm: List[np.ndarray]
    back_mm: np.ndarray
    step_period_s: float
    settle_reads: int
    settle_poll_s: float
    settle_timeout_s: float

    @property
    def n_poses(self) -> int:
        """Number of poses N."""
        return int(self.poses_mm.shape[0])

    @property
    def n_samples(self) -> int:
        """Foot-position writes, ramps included."""
        return sum(len(r) for r in self.ramps_mm) + len(self.back_mm)

    @property
    def min_duration_s(self) -> float:
        """Ramps plus the shortest hold of every pose (each pose settles at once), s."""
        return self.n_samples * self.step_period_s + self.n_poses * (
            self.settle_reads * self.settle_poll_s
        )

    @property
    def max_duration_s(self) -> float:
        """Ramps plus the longest hold of every pose (none settles), s."""
        return self.n_samples * self.step_period_s + self.n_poses * self.settle_timeout_s

    def describe(self) -> Dict[str, Any]:
        """The plan's settings for the log header."""
        return {
            "poses": self.n_poses,
            "samples": self.n_samples,
            "step_period_s": self.step_period_s,
            "settle_reads": self.settle_reads,
            "settle_poll_s": self.settle_poll_s,
            "settle_timeout_s": self.settle_timeout_s,
        }


def grid_poses_mm(
    grid: Sequence[int] = DEFAULT_GRID, margin_mm: float = GRID_MARGIN_MM
) -> np.ndarray:
    """Foot positions (leg frame, mm, ``(N, 4, 3)``) on grids inside LEG_LIMIT, serpentine.

    ``grid`` gives the number of points along x, y, z (at least 2 along each, so every
    joint moves: x swings the thigh, y the shoulder, z the calf). Each leg has its own
    grid, shifted from the others' by a fraction of a grid step, so that the four legs
    sample different points (and different byte roundings) of the same workspace.
    Consecutive poses differ in one coordinate by one grid step.
    """
    if len(grid) != 3 or any(int(n) < 2 or int(n) > 20 for n in grid):
        raise ParameterError(
            f"grid {tuple(grid)} needs 2-20 points along each of x, y, z",
            "e.g. --grid 4 3 4",
        )
    legs = len(LEG_NAMES)
    counts = [int(n) for n in grid]
    per_leg = []
    for k in range(legs):
        axes = []
        for (lo, hi), n in zip(LEG_LIMIT_MM, counts):
            full = (hi - lo) - 2 * margin_mm
            shift = full / (2 * n - 1)  # half a grid step of the shortened span
            start = lo + margin_mm + shift * k / (legs - 1)
            axes.append(start + np.arange(n) * (full - shift) / (n - 1))
        per_leg.append(axes)
    out: List[List[List[float]]] = []
    for iz in range(counts[2]):
        for iy_raw in range(counts[1]):
            iy = iy_raw if iz % 2 == 0 else counts[1] - 1 - iy_raw
            row = iz * counts[1] + iy_raw
            for ix_raw in range(counts[0]):
                ix = ix_raw if row % 2 == 0 else counts[0] - 1 - ix_raw
                out.append([[a[0][ix], a[1][iy], a[2][iz]] for a in per_leg])
    return np.array(out, dtype=float)


def _ramp(start: np.ndarray, end: np.ndarray, step_mm: float) -> np.ndarray:
    """Samples from ``start`` (excluded) to ``end`` (included), no foot moving > step_mm."""
    distance = float(np.linalg.norm(end - start, axis=-1).max())
    n = max(1, int(np.ceil(distance / step_mm - 1e-9)))
    u = np.arange(1, n + 1)[:, None, None] / n
    return start + u * (end - start)


def plan_kinematics(
    grid: Sequence[int] = DEFAULT_GRID,
    step_mm: float = DEFAULT_STEP_MM,
    step_period_s: float = DEFAULT_STEP_PERIOD_S,
    settle_reads: int = DEFAULT_SETTLE_READS,
    settle_poll_s: float = DEFAULT_SETTLE_POLL_S,
    settle_timeout_s: float = DEFAULT_SETTLE_TIMEOUT_S,
) -> KinematicPlan:
    """The poses and ramps of a kinematic calibration (:func:`grid_poses_mm`).

    Raises:
        ParameterError: a bad grid, step or time.
        SafetyError: a sample outside LEG_LIMIT (cannot happen with a valid grid; checked
            anyway, since nothing may be sent that was not checked).
    """
    from dogzilla_gait.deploy.wire.frames import leg_limit_violations

    checks = (
        ("step", step_mm, 0.1, 20.0, "mm"),
        ("step period", step_period_s, 0.001, 1.0, "s"),
        ("settle poll", settle_poll_s, 0.001, 1.0, "s"),
        ("settle timeout", settle_timeout_s, 0.01, 60.0, "s"),
    )
    check_ranges(checks)
    if not 1 <= int(settle_reads) <= 100:
        raise ParameterError(f"settle reads {settle_reads} is not in [1, 100]", "e.g. 3")
    poses = grid_poses_mm(grid)
    stance = np.tile(np.asarray(STANCE_MM, dtype=float), (len(LEG_NAMES), 1))
    ramps = []
    previous = stance
    for pose in poses:
        ramps.append(_ramp(previous, pose, step_mm))
        previous = pose
    back = _ramp(previous, stance, step_mm)
    problems = leg_limit_violations(np.concatenate(ramps + [back]))
    if problems:
        raise SafetyError(
            f"the calibration plan leaves LEG_LIMIT, nothing was sent: {'; '.join(problems)}",
            "use a grid inside LEG_LIMIT (x ±35, y ±18, z 75-115 mm)",
        )
    return KinematicPlan(
        poses,
        ramps,
        back,
        float(step_period_s),
        int(settle_reads),
        float(settle_poll_s),
        float(settle_timeout_s),
    )


# ---------------------------------------------------------------------------------------
# Running the session
# ---------------------------------------------------------------------------------------
def utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _send_ramp(dog: Any, samples: np.ndarray, period_s: float, clock: Callable[[], float]) -> float:
    """Write the samples on an absolute schedule; returns the last one's send time."""
    t0 = clock()
    sent = t0
    for k, feet in enumerate(samples):
        wait = t0 + k * period_s - clock()
        if wait > 0:
            time.sleep(wait)
        sent = dog.write_leg_positions(feet)
    return sent


def _settle(dog: Any, plan: KinematicPlan, clock: Callable[[], float]) -> Dict[str, Any]:
    """Read the servos until ``settle_reads`` read-backs in a row are identical."""
    start = clock()
    same = 0
    reads = 0
    last: Optional[bytes] = None
    t_request = t_reply = start
    while True:
        t_request = clock()
        data = bytes(dog.read(registers.MOTOR_ANGLE, registers.N_MOTORS)[: registers.N_MOTORS])
        t_reply = clock()
        reads += 1
        same = same + 1 if data == last else 1
        last = data
        settled = same >= plan.settle_reads
        if settled or t_reply - start >= plan.settle_timeout_s:
            break
        time.sleep(plan.settle_poll_s)
    return {
        "readback_deg": np.round(bytemaps.decode_motor_angles(last), 6).tolist(),
        "readback_bytes": last.hex(),
        "read_request_t_s": t_request,
        "read_reply_t_s": t_reply,
        "settled": settled,
        "reads": reads,
        "hold_s": t_reply - start,
    }


def run_kinematics(
    dog: Any,
    plan: KinematicPlan,
    log: IO[str],
    header: Dict[str, Any],
    clock: Callable[[], float] = time.monotonic,
    on_pose: Optional[Callable[[int, Dict[str, Any]], None]] = None,
) -> Dict[str, Any]:
    """Run the plan on an open driver and log every pair; returns the ``end`` record.

    The caller holds the driver as a context manager, which sends stop and stand on
    every way out; this function ramps back to the stance when it completes.
    """
    t_start = clock()
    firmware = dog.read_firmware()
    battery = dog.read_battery()
    head = dict(header, firmware=firmware, battery_pct=battery, start_t_s=t_start)
    log.write(json.dumps(head) + "\n")
    dog.stand()
    time.sleep(0.5)  # the stand command is not instantaneous on the robot
    for index, (pose, ramp) in enumerate(zip(plan.poses_mm, plan.ramps_mm)):
        sent = _send_ramp(dog, ramp, plan.step_period_s, clock)
        record: Dict[str, Any] = {
            "type": "pose",
            "index": index,
            "command_mm": pose.tolist(),
            "wire_mm": np.round(
                bytemaps.decode_leg_positions(bytemaps.encode_leg_positions(pose)), 6
            ).tolist(),
            "sent_t_s": sent,
        }
        record.update(_settle(dog, plan, clock))
        # A lifted body stays level whatever the legs do; one standing on them tilts.
        record["imu_deg"] = [round(float(v), 4) for v in dog.read_imu()]
        log.write(json.dumps(record) + "\n")
        if on_pose is not None:
            on_pose(index, record)
    _send_ramp(dog, plan.back_mm, plan.step_period_s, clock)
    end = {
        "type": "end",
        "completed": True,
        "poses": plan.n_poses,
        "battery_pct": dog.read_battery(),
        "duration_s": clock() - t_start,
    }
    log.write(json.dumps(end) + "\n")
    return end
