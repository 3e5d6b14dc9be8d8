"""The bench robot as the emulator's body: ``emulate --pty --sim --robot SPEC|random:SEED``.

:class:`BenchBody` implements the emulator's body protocol
(:class:`dogzilla_gait.emulator.virtual_robot.BodyBackend`: stand, command_feet,
command_motors, motor_angles_deg, imu_deg, advance, reset; and ``summary`` like the env's
simulated body) on the model of :mod:`dogzilla_gait.bench_robot.model`, with physics of its
own (:mod:`~dogzilla_gait.bench_robot.servo`):

- every 1 ms physics step the 12 servo loops read their output angles, compute a duty,
  and the motors' torques on the torque-speed line of the sagging supply go onto the
  motor joints; the dry friction of each gearbox is set from its speed (Stribeck);
- commands reach a servo ``command_delay_s`` after they arrived; a servo's angle is its
  output joint's plus its hidden zero offset (the servo thinks it is where it is not);
- foot commands go through the firmware's IK in the hidden geometry
  (:func:`~dogzilla_gait.bench_robot.firmware.firmware_ik`), then the vendor's servo
  mapping; servo commands are clipped to MOTOR_LIMIT; ``stand`` puts the feet at the
  vendor's stance (0, 0, 105) mm through the same IK;
- a motor-angle read samples the outputs 0 to ``read_jitter_max_s`` before the time it is
  asked at (the log records the request's time, not the sample's);
- time follows the emulator's clock as the env's body does: each call steps up to its
  time, at most ``max_catchup_s`` of simulated time and ``max_step_wall_s`` of wall time,
  and the rest of a gap is skipped and counted.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any, Deque, Dict, List, Optional, Tuple

import mujoco
import numpy as np

from dogzilla_gait.bench_robot import servo
from dogzilla_gait.bench_robot.firmware import firmware_ik
from dogzilla_gait.bench_robot.model import (
    LIFTED_HEIGHT_M,
    build_model,
    foot_site_name,
    servo_addresses,
)
from dogzilla_gait.bench_robot.spec import PER_SERVO, BenchSpec, load_spec
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.kinematics import (
    DEFAULT_STANCE_Z_MM,
    LEG_NAMES,
    MOTOR_LIMIT_DEG,
    joint_to_servo,
    servo_to_joint,
)

MAX_CATCHUP_S = 0.25
MAX_STEP_WALL_S = 0.010
FALL_TILT_DEG = 40.0
MIN_BASE_HEIGHT_M = 0.05
PATH_PERIOD_S = 0.05  # 20 path rows per simulated second
HISTORY_STEPS = 8  # output angles kept for the reads' look back (ms at 1 ms steps)
STANCE_MM = np.tile([0.0, 0.0, DEFAULT_STANCE_Z_MM], (4, 1))


def make_bench_body(
    robot: str, calibration: Any = None, lifted: bool = False, **options: Any
) -> BenchBody:
    """The factory ``emulate --sim --robot`` is handed: the robot ``robot`` names.

    Raises:
        ConfigError: a calibration was given (the spec is the robot), or a bad spec.
    """
    if calibration is not None:
        raise ConfigError("--robot defines its own calibration", "drop --calibration")
    return BenchBody(load_spec(robot), lifted=lifted, **options)


def rotation_rpy(quat: np.ndarray) -> Tuple[float, float, float]:
    """Roll, pitch, yaw (rad, ZYX Euler) of a unit quaternion (w, x, y, z), from its
    rotation matrix's third row and first column."""
    w, x, y, z = (float(v) for v in quat)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    yaw = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
    return math.atan2(r21, r22), -math.asin(max(-1.0, min(1.0, r20))), yaw


class BenchBody:
    """A bench robot driven by the emulator (see the module docstring).

    Args:
        spec: the robot.
        lifted: the base welded in the air (the robot on a stand).
        imu_yaw_drift_degps: the IMU's yaw drift, deg/s of emulator time.
        max_catchup_s, max_step_wall_s: the most simulated and wall time one call steps.
    """

    def __init__(
        self,
        spec: BenchSpec,
        lifted: bool = False,
        imu_yaw_drift_degps: float = 0.0,
        max_catchup_s: float = MAX_CATCHUP_S,
        max_step_wall_s: float = MAX_STEP_WALL_S,
    ) -> None:
        self.spec = spec
        self.lifted = lifted
        self.imu_yaw_drift_degps = float(imu_yaw_drift_degps)
        self.max_catchup_s = float(max_catchup_s)
        self.max_step_wall_s = float(max_step_wall_s)
        self.model = build_model(spec, lifted)
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self.lock = threading.RLock()
        self._motor_q, self._motor_v, self._gap_q, self._gap_v = servo_addresses(self.model)
        self._free = not lifted
        self._foot_sites = [self.model.site(foot_site_name(leg)).id for leg in LEG_NAMES]
        self._servo = {name: spec.array(name) for name in PER_SERVO}
        self._rng = np.random.default_rng([spec.seed, 2])
        self._stance_deg, unreachable = self._firmware_servo_deg(STANCE_MM, np.zeros((4, 3)))
        if unreachable:
            raise ConfigError(
                "the robot spec's legs cannot reach the stance 105 mm below the thigh joints",
                "give l2_m + l3_m above 0.105 m",
            )
        self._counts = {"feet": 0, "motors": 0, "stand": 0}
        self._clock0: Optional[float] = None
        self._t0: Optional[float] = None
        self._skipped_s = self._skipped_commanded_s = 0.0
        self._time_before_s = self._distance_before_m = 0.0
        self._max_tilt_deg, self._falls, self._fallen = 0.0, 0, False
        self._instabilities, self._unreachable = 0, 0
        self._reasons: List[str] = []
        self._first_cmd: Optional[Tuple[float, float]] = None
        self._last_cmd: Optional[Tuple[float, float]] = None
        self._path: List[List[float]] = []
        self._yaw_deg = 0.0
        self._queue: Deque[Tuple[float, np.ndarray]] = collections.deque()
        self._history: Deque[Tuple[float, np.ndarray]] = collections.deque(maxlen=HISTORY_STEPS)
        self._reset_state()

    # --- the firmware ---------------------------------------------------------------------
    def _firmware_servo_deg(
        self, feet_mm: np.ndarray, keep_deg: np.ndarray
    ) -> Tuple[np.ndarray, int]:
        """Servo angles (deg, (4, 3)) the firmware's IK gives, unreachable legs keeping
        ``keep_deg``'s; and how many legs could not reach."""
        s = self.spec
        q, reachable = firmware_ik(feet_mm, s.body_length_m, s.body_width_m, s.l1_m, s.l2_m, s.l3_m)
        servo_deg = joint_to_servo(q)
        servo_deg[~reachable] = keep_deg[~reachable]
        return servo_deg, int((~reachable).sum())

    def _joint_target(self, servo_deg: np.ndarray) -> np.ndarray:
        """The true output angles (rad, (12,)) at which each servo reads ``servo_deg``."""
        clipped = np.clip(
            np.asarray(servo_deg, dtype=float).reshape(4, 3),
            MOTOR_LIMIT_DEG[:, 0],
            MOTOR_LIMIT_DEG[:, 1],
        )
        offset = self._servo["zero_offset_deg"].reshape(4, 3)
        return servo_to_joint(clipped - offset).reshape(-1)

    def _output_q(self) -> np.ndarray:
        qpos = self.data.qpos
        return qpos[self._motor_q] + qpos[self._gap_q]

    def _servo_deg_of(self, q_out: np.ndarray) -> np.ndarray:
        """What the servos read at these output angles (deg, (4, 3)): their zero offsets."""
        return joint_to_servo(q_out.reshape(4, 3)) + self._servo["zero_offset_deg"].reshape(4, 3)

    # --- BodyBackend ----------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the stance, standing still (measurements keep accumulating)."""
        with self.lock:
            self._end_segment()
            self._reset_state()

    def stand(self, t_s: float) -> None:
        """Command the firmware's stance: feet at (0, 0, 105) mm through its IK."""
        with self.lock:
            self._advance(t_s)
            self._command(self._stance_deg, t_s)
            self._counts["stand"] += 1

    def command_feet(self, feet_mm: np.ndarray, t_s: float) -> None:
        """Feet to leg-frame targets (mm, (4, 3)) through the firmware's hidden-geometry IK."""
        with self.lock:
            self._advance(t_s)
            servo_deg, unreachable = self._firmware_servo_deg(feet_mm, self._last_servo_deg)
            self._unreachable += unreachable
            self._command(servo_deg, t_s)
            self._counts["feet"] += 1
            self._mark_command()

    def command_motors(self, servo_deg: np.ndarray, t_s: float) -> None:
        """Servos to these angles (deg, (4, 3)), clipped to MOTOR_LIMIT."""
        with self.lock:
            self._advance(t_s)
            self._command(np.asarray(servo_deg, dtype=float).reshape(4, 3), t_s)
            self._counts["motors"] += 1
            self._mark_command()

    def motor_angles_deg(self, t_s: float) -> np.ndarray:
        """The servos' readings (deg, (4, 3)), sampled 0-``read_jitter_max_s`` before ``t_s``."""
        with self.lock:
            self._advance(t_s)
            sample_s = self._sim_time(t_s) - self._rng.uniform(0.0, self.spec.read_jitter_max_s)
            return self._servo_deg_of(self._output_at(sample_s))

    def imu_deg(self, t_s: float) -> Tuple[float, float, float]:
        """Roll, pitch and yaw of the base (deg), the yaw with the IMU's drift."""
        with self.lock:
            self._advance(t_s)
            roll, pitch, yaw = (math.degrees(v) for v in rotation_rpy(self._quat()))
            if self.imu_yaw_drift_degps and self._clock0 is not None:
                yaw = (
                    yaw + self.imu_yaw_drift_degps * (t_s - self._clock0) + 180.0
                ) % 360.0 - 180.0
            return roll, pitch, yaw

    def advance(self, t_s: float) -> None:
        """Step the physics up to ``t_s`` (capped like every call)."""
        with self.lock:
            self._advance(t_s)

    # --- measurements ---------------------------------------------------------------------
    def base_position_m(self) -> np.ndarray:
        """Base position in the world (m, (3,))."""
        with self.lock:
            return (
                self.data.qpos[0:3].copy() if self._free else np.array([0.0, 0.0, LIFTED_HEIGHT_M])
            )

    def foot_positions_m(self) -> np.ndarray:
        """The foot sites in the world (m, (4, 3), LEGS order)."""
        with self.lock:
            return self.data.site_xpos[self._foot_sites].copy()

    def output_angles_rad(self) -> np.ndarray:
        """The servos' true output angles (rad, (4, 3))."""
        with self.lock:
            return self._output_q().reshape(4, 3)

    @property
    def elapsed_s(self) -> float:
        """Simulated time since the start, summed over resets (s)."""
        with self.lock:
            return self._time_before_s + float(self.data.time)

    @property
    def distance_x_m(self) -> float:
        """Displacement of the base along world x since the start, summed over resets (m)."""
        with self.lock:
            return self._distance_before_m + (self._x() - self._home_x)

    def summary(self) -> Dict[str, Any]:
        """What the robot did (the keys of the env body's summary, plain values)."""
        with self.lock:
            first, last = self._first_cmd, self._last_cmd
            window = last[0] - first[0] if first and last else 0.0
            walked = last[1] - first[1] if first and last else 0.0
            return {
                "distance_x_m": self.distance_x_m,
                "commanded_s": window,
                "commanded_distance_x_m": walked,
                "mean_speed_mps": walked / window if window > 0 else 0.0,
                "base_position_m": [float(v) for v in self.base_position_m()],
                "max_tilt_deg": self._max_tilt_deg,
                "falls": self._falls,
                "fallen": self._fallen,
                "instabilities": self._instabilities,
                "instability_reasons": list(self._reasons),
                "sim_time_s": self.elapsed_s,
                "skipped_s": self._skipped_s,
                "skipped_commanded_s": self._skipped_commanded_s,
                "unreachable_targets": self._unreachable,
                "commands": dict(self._counts),
                "world": {"imu_yaw_drift_degps": self.imu_yaw_drift_degps},
                "robot": self.spec.to_json(),
                "supply_v": self._voltage,
                "path": [list(row) for row in self._path],
                "final_yaw_deg": self._unwrapped_yaw_deg(),
            }

    # --- internals ------------------------------------------------------------------------
    def _quat(self) -> np.ndarray:
        return self.data.qpos[3:7] if self._free else np.array([1.0, 0.0, 0.0, 0.0])

    def _x(self) -> float:
        return float(self.data.qpos[0]) if self._free else 0.0

    def _unwrapped_yaw_deg(self) -> float:
        yaw = math.degrees(rotation_rpy(self._quat())[2])
        self._yaw_deg += (yaw - self._yaw_deg + 180.0) % 360.0 - 180.0
        return self._yaw_deg

    def _sim_time(self, t_s: float) -> float:
        assert self._t0 is not None
        now = float(self.data.time)
        return min(max(t_s - self._t0, now - self.dt * (HISTORY_STEPS - 1)), now)

    def _output_at(self, sample_s: float) -> np.ndarray:
        """Output angles (rad, (12,)) at simulated time ``sample_s``, interpolated between
        the last steps (the current state when it is later)."""
        rows = list(self._history) + [(float(self.data.time), self._output_q())]
        for (t_a, q_a), (t_b, q_b) in zip(rows[:-1], rows[1:]):
            if t_a <= sample_s <= t_b and t_b > t_a:
                return q_a + (sample_s - t_a) / (t_b - t_a) * (q_b - q_a)
        return rows[0][1] if sample_s < rows[0][0] else rows[-1][1]

    def _command(self, servo_deg: np.ndarray, t_s: float) -> None:
        """Queue a command; it reaches each servo ``command_delay_s`` after ``t_s``."""
        self._last_servo_deg = np.clip(servo_deg, MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1])
        self._queue.append((self._sim_time(t_s), self._joint_target(servo_deg)))

    def _mark_command(self) -> None:
        point = (self.elapsed_s, self.distance_x_m)
        if self._first_cmd is None:
            self._first_cmd = point
            self._yaw_deg = math.degrees(rotation_rpy(self._quat())[2])
            self._next_path_s = point[0]
            self._record_path()
        self._last_cmd = point

    def _record_path(self) -> None:
        elapsed = self._time_before_s + float(self.data.time)
        if self._first_cmd is None or elapsed + 1e-9 < self._next_path_s:
            return
        x, y = (float(v) for v in self.data.qpos[0:2]) if self._free else (0.0, 0.0)
        self._path.append([elapsed - self._first_cmd[0], x, y, self._unwrapped_yaw_deg()])
        self._next_path_s = self._first_cmd[0] + PATH_PERIOD_S * len(self._path)

    def _reset_state(self) -> None:
        """The robot at its stance, the feet on the floor, servos holding the stance."""
        mujoco.mj_resetData(self.model, self.data)
        target = self._joint_target(self._stance_deg)
        self.data.qpos[self._motor_q] = target
        mujoco.mj_kinematics(self.model, self.data)
        if self._free:  # lower the base until the lowest foot sphere touches the floor
            lowest = float(self.data.site_xpos[self._foot_sites, 2].min())
            self.data.qpos[2] += self.spec.foot_radius_m - lowest
        mujoco.mj_forward(self.model, self.data)
        self._target = target.copy()
        self._last_servo_deg = self._stance_deg.copy()
        self._queue.clear()
        self._history.clear()
        self._voltage = self.spec.supply_v
        self._home_x = self._x()
        self._next_path_s = 0.0
        self._t0 = None

    def _end_segment(self) -> None:
        self._distance_before_m += self._x() - self._home_x
        self._time_before_s += float(self.data.time)

    def _skip(self, gap_s: float) -> None:
        self._skipped_s += gap_s
        if self._first_cmd is not None:
            self._skipped_commanded_s += gap_s
        assert self._t0 is not None
        self._t0 += gap_s

    def _targets_now(self) -> np.ndarray:
        """The target each servo has received by now (rad, (12,)): delays are per servo."""
        now = float(self.data.time)
        delay = self._servo["command_delay_s"]
        while self._queue and self._queue[0][0] + float(delay.max()) <= now:
            self._target = self._queue.popleft()[1]
        target = self._target.copy()
        for arrived, sent in self._queue:
            due = arrived + delay <= now
            target[due] = sent[due]
        return target

    def _servo_step(self) -> None:
        """One 1 ms tick of the 12 servo loops: torques and gearbox friction for the step."""
        p, qvel = self._servo, self.data.qvel
        out_speed = qvel[self._motor_v] + qvel[self._gap_v]
        motor_speed = qvel[self._motor_v]
        ratio = self._voltage / self.spec.nominal_v
        error = self._targets_now() - self._output_q()
        duty = servo.position_duty(
            error, out_speed, ratio, p["kp_nm_per_rad"], p["kd_nms_per_rad"], p["deadband_rad"],
            p["pwm_deadband"], p["stall_torque_nm"],
        )  # fmt: skip
        torque = servo.motor_torque(
            duty, motor_speed, ratio, p["stall_torque_nm"], p["no_load_speed_radps"]
        )
        self.data.qfrc_applied[self._motor_v] = torque
        self.model.dof_frictionloss[self._motor_v] = servo.friction_budget(
            motor_speed, p["coulomb_nm"], p["stribeck_nm"], p["stribeck_speed_radps"]
        )
        self._voltage, _ = servo.supply_voltage(
            self.spec.supply_v,
            self.spec.sag_ohm,
            torque,
            p["stall_torque_nm"],
            p["stall_current_a"],
        )

    def _advance(self, t_s: float) -> None:
        if self._clock0 is None:
            self._clock0 = t_s
        if self._t0 is None:
            self._t0 = t_s - float(self.data.time)
        lag = (t_s - self._t0) - float(self.data.time)
        if lag > self.max_catchup_s:
            self._skip(lag - self.max_catchup_s)
            lag = self.max_catchup_s
        n = int(math.floor(lag / self.dt + 1e-9))
        give_up = time.perf_counter() + self.max_step_wall_s
        for i in range(n):
            if time.perf_counter() > give_up:
                self._skip((n - i) * self.dt)
                break
            self._history.append((float(self.data.time), self._output_q()))
            self._servo_step()
            try:
                mujoco.mj_step(self.model, self.data)
            except mujoco.FatalError as exc:
                self._unstable(f"MuJoCo error at t = {self.data.time:.3f} s: {exc}", t_s)
                return
            self._record_path()
            self._watch_tilt()
        if (
            not np.all(np.isfinite(self.data.qpos))
            or self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number
        ):
            self._unstable("non-finite state or bad acceleration", t_s)

    def _watch_tilt(self) -> None:
        """Max tilt and falls, from the base's up axis and height."""
        if not self._free:
            return
        _, x, y, _ = (float(v) for v in self.data.qpos[3:7])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))
        height = float(self.data.qpos[2])
        self._max_tilt_deg = max(self._max_tilt_deg, tilt)
        if not self._fallen and (tilt > FALL_TILT_DEG or height < MIN_BASE_HEIGHT_M):
            self._fallen, self._falls = True, self._falls + 1
        elif self._fallen and tilt < FALL_TILT_DEG / 2 and height > MIN_BASE_HEIGHT_M:
            self._fallen = False

    def _unstable(self, reason: str, t_s: float) -> None:
        """Count an instability and start again from the stance now."""
        self._instabilities += 1
        self._reasons = (self._reasons + [reason])[-5:]
        self._end_segment()
        self._reset_state()
        self._t0 = t_s
