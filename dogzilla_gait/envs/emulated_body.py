"""The emulator's MuJoCo body: commands received on the wire move the simulated robot.

:class:`SimBody` implements :class:`dogzilla_gait.emulator.virtual_robot.BodyBackend` on the
scene of :func:`dogzilla_gait.envs.model.load_model`, so ``dogzilla-gait emulate --pty
--sim`` is a virtual robot whose replay can be measured through the real wire protocol.

Time: the simulation follows the emulator's monotonic clock. Every call with a time
``t_s`` first steps the physics (the ctrl in force held) up to ``t_s`` on the simulation's
clock, then applies the new command; the emulator's serving thread also calls
:meth:`SimBody.advance` between frames (about every 20 ms when idle), so time passes while
no frame comes. A call never steps more than ``max_catchup_s`` of simulated time, nor for
longer than ``max_step_wall_s`` of wall-clock time, so the emulator keeps answering: when
the thread was stalled, or the physics runs slower than real time (a loaded machine), the
rest of the gap is skipped (the world pauses for it, and the command lands at the time it
arrived). Skipped time is counted in ``summary()["skipped_s"]``, and the part of it after
the first foot or servo command in ``"skipped_commanded_s"``: a replay with any of that
was not simulated faithfully (``emulate --sim`` says so in its summary line).

Commands, with the same limit checks as the emulator's kinematic body:

- feet (vendor leg frame, mm, LEGS order) → body frame → closed-form IK → servo angles;
  a leg whose target is out of reach keeps its previous target;
- servo angles (deg) clipped to MOTOR_LIMIT → joint angles (servo_to_joint) → ctrl,
  clipped to the actuators' ctrl range (the joint ranges);
- stand → the ``home`` keyframe's ctrl (feet 105 mm below the thigh joints).

With a calibration that has a ``servos`` section the robot's servos are those: the model's
native terms (kp, kv, damping, frictionloss, armature: :func:`~dogzilla_gait.envs.model.
load_model`), and each command reaches the servos ``delay_s`` after the moment it
arrived, not after the physics step it arrived in: each step's ctrl is the mean of the
delayed commands over that step (:func:`~dogzilla_gait.envs.servo_ctrl.step_mean_ctrl`),
then slewed no faster than ``max_speed_radps`` and passed through the ``deadband_rad``
(:func:`~dogzilla_gait.envs.servo_ctrl.rate_limit_ctrl`,
:func:`~dogzilla_gait.envs.servo_ctrl.deadband_ctrl` on each stretch of physics steps, their
state carried between stretches).
Without one, a command is the ctrl at once (the nominal emulator).

Reads report the simulated joint angles as servo angles (joint_to_servo) and the base's
roll, pitch, yaw in degrees, like the robot's registers; roll and pitch against gravity,
as a real IMU measures them (:func:`~dogzilla_gait.envs.residual_env.gravity_roll_pitch`,
the env's reading): on a slope a robot standing still reads the slope. A real servo
samples its angle when asked: a motor-angle read reports the joints at the moment the
request arrived, interpolated between the physics steps before and after it (the step
after is computed and undone, so a read does not change the motion); an IMU read reports
the last step's attitude.

Disturbed worlds (``emulate --sim --slope-deg D --payload-g G``): the floor pitched by
``slope_deg`` (> 0: the robot walking +x walks uphill) and a payload on the base at an
offset, made as the residual env makes them (:func:`~dogzilla_gait.envs.randomization.
apply_world` on the env's model with its payload body), so the env can score the same world.

Measurements for the user (:meth:`SimBody.summary`): base position, distance along world
x, mean forward speed over the commanded window, max tilt, falls, simulation
instabilities, and the walked ``path`` (rows ``[t_s, x_m, y_m, yaw_deg]`` every
``PATH_PERIOD_S`` of simulated time from the first foot or servo command, t_s counted from
it; yaw unwrapped, so a full turn reads 360) with its ``final_yaw_deg``.

Steering worlds: ``foot_friction`` sets each foot geom's sliding friction (LEGS order; the
feet's contact priority makes theirs the one used), so unequal feet pull the robot off its
heading; ``imu_yaw_drift_degps`` adds a yaw that grows linearly with the emulator's clock
to the IMU's reading only, as a real gyro drifts (the path keeps the true yaw).

An instability (MuJoCo warning, NaN, see :func:`~dogzilla_gait.envs.model.check_simulation`;
or a MuJoCo fatal error) resets the robot to ``home`` and is counted; it never raises into
the emulator's serving thread.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any, Deque, Dict, List, Optional, Sequence, Tuple

import mujoco
import numpy as np

from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs import randomization, servo_ctrl
from dogzilla_gait.envs import sim as sim_lib
from dogzilla_gait.envs.residual_env import gravity_roll_pitch
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    MOTOR_LIMIT_DEG,
    joint_angles_all,
    joint_to_servo,
    leg_frame_to_body,
    servo_to_joint,
)

DEFAULT_MAX_CATCHUP_S = 0.25  # simulated time per call: 125 steps, about 2.5 ms here
DEFAULT_MAX_STEP_WALL_S = 0.010  # compute per call: well below a 34 ms sample period
# Fall criteria: the defaults of DogzillaGaitEnv (fall_tilt_deg, min_base_height_m).
DEFAULT_FALL_TILT_DEG = 40.0
DEFAULT_MIN_BASE_HEIGHT_M = 0.05
MAX_REASONS = 5  # instability reasons kept for the summary
# What a read's look one step ahead saves and restores: everything the next step depends on.
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
# Where a payload sits without an offset given: the held-out world "payload-150g"'s camera
# mount, 30 mm forward of and 50 mm above the base frame.
DEFAULT_PAYLOAD_OFFSET_MM = (30.0, 0.0, 50.0)
MAX_PAYLOAD_KG = 1.0  # the disturbance ranges' limit: more than the robot's own mass
PATH_PERIOD_S = 0.05  # the summary's path: 20 rows per simulated second
MAX_FOOT_FRICTION = 5.0  # beyond any rubber on any floor; a typo rather than a world


def check_foot_friction(values: Sequence[float]) -> Tuple[float, float, float, float]:
    """Four sliding friction coefficients (FL, FR, RL, RR), each finite and in (0, 5].

    Raises:
        ConfigError: not four values, or one outside (0, 5].
    """
    if len(values) != 4:
        raise ConfigError(
            f"--foot-friction needs 4 values (FL,FR,RL,RR), got {len(values)}",
            "give e.g. --foot-friction 0.5,1.0,0.5,1.0",
        )
    out = tuple(float(v) for v in values)
    for leg, mu in zip(consts.LEG_NAMES, out):
        if not (math.isfinite(mu) and 0.0 < mu <= MAX_FOOT_FRICTION):
            raise ConfigError(
                f"--foot-friction of {leg} is {mu:g}, outside (0, {MAX_FOOT_FRICTION:g}]",
                "give each foot a friction coefficient such as 0.5 or 1.0",
            )
    return (out[0], out[1], out[2], out[3])


def unwrap_deg(previous_deg: float, wrapped_deg: float) -> float:
    """The angle equal to ``wrapped_deg`` modulo 360 nearest to ``previous_deg`` (deg)."""
    return previous_deg + ((wrapped_deg - previous_deg + 180.0) % 360.0 - 180.0)


def wrap_deg(angle_deg: float) -> float:
    """An angle in [-180, 180) deg."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def emulated_world(
    slope_deg: float = 0.0,
    payload_kg: float = 0.0,
    payload_offset_mm: Tuple[float, float, float] = DEFAULT_PAYLOAD_OFFSET_MM,
) -> randomization.World:
    """The disturbed world of ``emulate --sim --slope-deg D --payload-g G`` (checked).

    Raises:
        ConfigError: a slope beyond the disturbances' ±20 deg, a payload outside 0-1 kg.
    """
    values = (slope_deg, payload_kg) + tuple(payload_offset_mm)
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"slope and payload must be finite, got {values}", "give numbers")
    if abs(slope_deg) > randomization.MAX_SLOPE_DEG:
        raise ConfigError(
            f"a slope of {slope_deg:g} deg is steeper than {randomization.MAX_SLOPE_DEG:g} deg",
            f"give --slope-deg within ±{randomization.MAX_SLOPE_DEG:g}",
        )
    if not 0.0 <= payload_kg <= MAX_PAYLOAD_KG:
        raise ConfigError(
            f"a payload of {1000 * payload_kg:g} g is outside 0-{1000 * MAX_PAYLOAD_KG:g} g",
            f"give --payload-g between 0 and {1000 * MAX_PAYLOAD_KG:g}",
        )
    offset_m = tuple(float(v) / 1000.0 for v in payload_offset_mm)
    return randomization.World(
        slope_pitch_deg=float(slope_deg),
        payload_kg=float(payload_kg),
        payload_offset_m=(offset_m[0], offset_m[1], offset_m[2]),
        latency_s=0.0,  # the emulator applies a command when its frame arrives
    )


def quat_to_rpy(quat: np.ndarray) -> Tuple[float, float, float]:
    """Roll, pitch, yaw (rad, ZYX Euler angles) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in quat)
    roll, pitch = sim_lib.Simulation.roll_pitch((w, x, y, z))
    return roll, pitch, sim_lib.heading_rad(w, x, y, z)


def tilt_deg(quat: np.ndarray) -> float:
    """Angle between the body's up axis and the world's (deg) of a quaternion (w, x, y, z)."""
    _, x, y, _ = (float(v) for v in quat)
    up_z = 1.0 - 2.0 * (x * x + y * y)  # z of the rotated z axis
    return math.degrees(math.acos(max(-1.0, min(1.0, up_z))))


def _body_model(
    model: Optional[mujoco.MjModel],
    calibration: Optional[Calibration],
    lifted: bool,
    world: randomization.World,
    disturbed: bool,
) -> mujoco.MjModel:
    """The body's model: the given one, the residual env's with the world (a slope or a
    payload), or the robot's own (lifted or on the floor)."""
    if disturbed and (lifted or model is not None):
        raise ConfigError(
            "a slope or payload needs the robot on the floor of the env's model",
            "drop --lifted (and pass no model) with --slope-deg or --payload-g",
        )
    if disturbed:  # the residual env's model: its payload body, the world applied alike
        extend = randomization.add_payload_body
        model = sim_lib.Simulation(calibration, extend_spec=extend).model
        randomization.apply_world(model, model, world, randomization.WorldIds.lookup(model))
        return model
    if model is None:
        return model_lib.load_model(calibration=calibration, lifted=lifted)
    return model


class SimBody:
    """A :class:`~dogzilla_gait.emulator.virtual_robot.BodyBackend` that steps the MuJoCo model.

    All public methods take an internal lock: the emulator's serving thread calls the
    backend methods while another thread may read :meth:`summary`.

    Args:
        model: the model to simulate (default: the packaged scene).
        max_catchup_s: most simulated time one call steps, s (see the module docstring).
        max_step_wall_s: most wall-clock time one call spends stepping, s.
        fall_tilt_deg: tilt of the body's up axis that counts as a fall, deg.
        min_base_height_m: base height below which the robot has fallen, m. The robot is
            upright again (and can fall again) once its tilt is below half of
            ``fall_tilt_deg`` and its base above this height.
        calibration: the geometry and servo zero of this robot's firmware (its IK of foot
            commands, its servo angles); default the assumed ones. Pass a ``model`` built
            for the same calibration (:func:`~dogzilla_gait.envs.model.load_model`).
        lifted: without a ``model``, build one whose base is held in the air (the robot
            on a stand, legs free).
        slope_deg: floor gradient along x, deg (> 0 uphill for a robot walking +x).
        payload_kg: mass on the base, kg, at ``payload_offset_mm`` (base frame: x
            forward, y left, z up).
        payload_offset_mm: where the payload sits, mm.
        foot_friction: sliding friction of the FL, FR, RL, RR foot geoms (default: the
            model's).
        imu_yaw_drift_degps: drift of the IMU's reported yaw, deg/s of emulator time.

    Attributes:
        model, data: the MuJoCo model and its state (hold :attr:`lock` to read ``data``).
        ids: the model's ids (:func:`~dogzilla_gait.envs.constants.lookup_ids`).
    """

    def __init__(
        self,
        model: Optional[mujoco.MjModel] = None,
        max_catchup_s: float = DEFAULT_MAX_CATCHUP_S,
        max_step_wall_s: float = DEFAULT_MAX_STEP_WALL_S,
        fall_tilt_deg: float = DEFAULT_FALL_TILT_DEG,
        min_base_height_m: float = DEFAULT_MIN_BASE_HEIGHT_M,
        calibration: Optional[Calibration] = None,
        lifted: bool = False,
        slope_deg: float = 0.0,
        payload_kg: float = 0.0,
        payload_offset_mm: Tuple[float, float, float] = DEFAULT_PAYLOAD_OFFSET_MM,
        foot_friction: Optional[Sequence[float]] = None,
        imu_yaw_drift_degps: float = 0.0,
    ) -> None:
        if not (max_catchup_s > 0 and max_step_wall_s > 0):
            raise ValueError(
                f"max_catchup_s and max_step_wall_s must be > 0, got {max_catchup_s!r}, "
                f"{max_step_wall_s!r}"
            )
        self.calibration = calibration
        self._geometry = calibration.geometry if calibration is not None else DEFAULT_GEOMETRY
        self.world = emulated_world(slope_deg, payload_kg, payload_offset_mm)
        model = _body_model(model, calibration, lifted, self.world, bool(slope_deg or payload_kg))
        self.model = model
        gravity = np.array(self.model.opt.gravity)
        self._up = -gravity / np.linalg.norm(gravity)
        self.data = mujoco.MjData(self.model)
        self.ids = consts.lookup_ids(self.model)
        self._set_steering_world(foot_friction, imu_yaw_drift_degps)
        self.max_catchup_s = float(max_catchup_s)
        self.max_step_wall_s = float(max_step_wall_s)
        self.fall_tilt_deg = float(fall_tilt_deg)
        self.min_base_height_m = float(min_base_height_m)
        self.lock = threading.RLock()
        self.dt = float(self.model.opt.timestep)
        self._state_size = mujoco.mj_stateSize(self.model, STATE_SPEC)
        self._home_ctrl = model_lib.home_ctrl(self.model)
        self._ctrl_low = self.model.actuator_ctrlrange[self.ids.actuators, 0].reshape(4, 3)
        self._ctrl_high = self.model.actuator_ctrlrange[self.ids.actuators, 1].reshape(4, 3)
        root = self.model.joint(consts.ROOT_JOINT)
        self._root_qpos = int(root.qposadr[0])
        # Measurements, cumulative over resets.
        self._distance_before_m = 0.0  # x displacement of the segments before the last reset
        self._time_before_s = 0.0  # simulated time of those segments
        self._skipped_s = 0.0
        self._skipped_commanded_s = 0.0
        self._max_tilt_deg = 0.0
        self._tilt_integral = 0.0  # deg·s, summed over the physics steps
        self._falls = 0
        self._fallen = False
        self._instabilities = 0
        self._reasons: List[str] = []
        self._unreachable = 0
        self._counts = {"feet": 0, "motors": 0, "stand": 0}
        self._first_cmd: Optional[Tuple[float, float]] = None  # (elapsed s, distance m)
        self._last_cmd: Optional[Tuple[float, float]] = None
        self._t0: Optional[float] = None
        self._home_x = 0.0
        self._good_x = 0.0
        servos = calibration.servos if calibration is not None else None
        self._servos = servos
        if servos is not None:
            self._delay_s = model_lib.servo_arrays(servos, "delay_s")
            self._max_speed = model_lib.servo_arrays(servos, "max_speed_radps")
            self._deadband = model_lib.servo_arrays(servos, "deadband_rad")
        # Commands on their way to the servos: (sim time they arrived, actuator ctrl (12,)).
        self._queue: Deque[Tuple[float, np.ndarray]] = collections.deque()
        self._reset_state()

    def _set_steering_world(
        self, foot_friction: Optional[Sequence[float]], imu_yaw_drift_degps: float
    ) -> None:
        """The feet's friction on the model, the IMU's yaw drift, and the path's state."""
        self.foot_friction = None if foot_friction is None else check_foot_friction(foot_friction)
        if self.foot_friction is not None:
            self.model.geom_friction[self.ids.foot_geoms, 0] = self.foot_friction
        if not math.isfinite(imu_yaw_drift_degps):
            raise ConfigError(
                f"--imu-yaw-drift {imu_yaw_drift_degps} is not a number", "give deg/s"
            )
        self.imu_yaw_drift_degps = float(imu_yaw_drift_degps)
        self._clock0: Optional[float] = None  # emulator time of the first timed call
        self._path: List[List[float]] = []  # [t_s, x_m, y_m, yaw_deg] from the first command
        self._yaw_deg = 0.0  # the base's yaw, unwrapped along the path
        self._next_path_s = 0.0  # elapsed time of the next path row

    # --- BodyBackend ----------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the ``home`` keyframe (measurements keep accumulating)."""
        with self.lock:
            self._end_segment(self._good_x)
            self._reset_state()

    def stand(self, t_s: float) -> None:
        """Command the ``home`` stance."""
        with self.lock:
            self._advance(t_s)
            self._command(self._home_ctrl[self.ids.actuators], t_s)
            self._counts["stand"] += 1

    def command_feet(self, feet_mm: np.ndarray, t_s: float) -> None:
        """Move the feet to leg-frame targets (mm, (4, 3), LEGS order) by the IK."""
        with self.lock:
            self._advance(t_s)
            feet = leg_frame_to_body(
                np.asarray(feet_mm, dtype=float).reshape(4, 3), None, self._geometry
            )
            q, reachable = joint_angles_all(feet, geometry=self._geometry, return_mask=True)
            servo = joint_to_servo(q, self.calibration)
            keep = ~np.asarray(reachable)
            self._unreachable += int(keep.sum())
            servo[keep] = joint_to_servo(self._ctrl_q(), self.calibration)[keep]
            self._apply_servo(servo, t_s)
            self._counts["feet"] += 1
            self._mark_command()

    def command_motors(self, servo_deg: np.ndarray, t_s: float) -> None:
        """Move the servos to these angles (deg, (4, 3), LEGS and joint order)."""
        with self.lock:
            self._advance(t_s)
            self._apply_servo(np.asarray(servo_deg, dtype=float).reshape(4, 3), t_s)
            self._counts["motors"] += 1
            self._mark_command()

    def motor_angles_deg(self, t_s: float) -> np.ndarray:
        """The simulated joint angles at ``t_s`` as servo angles (deg, (4, 3))."""
        with self.lock:
            self._advance(t_s)
            return joint_to_servo(self._joint_angles_at(t_s), self.calibration)

    def imu_deg(self, t_s: float) -> Tuple[float, float, float]:
        """Roll and pitch of the base against gravity, and its yaw (deg)."""
        with self.lock:
            self._advance(t_s)
            quat = self._quat()
            roll, pitch = gravity_roll_pitch(quat, self._up)
            yaw = math.degrees(quat_to_rpy(quat)[2])
            if self.imu_yaw_drift_degps:
                assert self._clock0 is not None  # set by the _advance above
                yaw = wrap_deg(yaw + self.imu_yaw_drift_degps * (t_s - self._clock0))
            return (math.degrees(roll), math.degrees(pitch), yaw)

    # --- measurements ---------------------------------------------------------------------
    def advance(self, t_s: float) -> None:
        """Step the physics up to the emulator time ``t_s``, the last command held (capped
        like every call)."""
        with self.lock:
            self._advance(t_s)

    def joint_angles_rad(self) -> np.ndarray:
        """Simulated joint angles (rad, (4, 3), LEGS and joint order)."""
        with self.lock:
            return self.data.qpos[self.ids.qpos_adr].reshape(4, 3).copy()

    def base_position_m(self) -> np.ndarray:
        """Base position in the world (m, (3,))."""
        with self.lock:
            return self.data.qpos[self._root_qpos : self._root_qpos + 3].copy()

    @property
    def distance_x_m(self) -> float:
        """Displacement of the base along world x since the start, summed over resets (m)."""
        with self.lock:
            return self._distance_before_m + (self._good_x - self._home_x)

    @property
    def tilt_integral_deg_s(self) -> float:
        """Tilt of the body's up axis from the floor normal integrated over the simulated
        time since the start (deg·s): its difference over a window, divided by the
        window's length, is the window's mean tilt."""
        with self.lock:
            return self._tilt_integral

    @property
    def elapsed_s(self) -> float:
        """Simulated time since the start, summed over resets (s)."""
        with self.lock:
            return self._time_before_s + float(self.data.time)

    def summary(self) -> Dict[str, Any]:
        """What the simulated robot did (plain values, ready for JSON).

        ``mean_speed_mps`` is the distance along x between the first and the last foot or
        servo command divided by the simulated time between them (0 before two commands).
        ``path`` and ``final_yaw_deg``: see the module docstring.
        """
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
                "world": {
                    "slope_pitch_deg": self.world.slope_pitch_deg,
                    "payload_kg": self.world.payload_kg,
                    "payload_offset_m": list(self.world.payload_offset_m),
                    "foot_friction": None
                    if self.foot_friction is None
                    else list(self.foot_friction),
                    "imu_yaw_drift_degps": self.imu_yaw_drift_degps,
                },
                "path": [list(row) for row in self._path],
                "final_yaw_deg": self._current_yaw_deg(),
            }

    # --- internals ------------------------------------------------------------------------
    def _quat(self) -> np.ndarray:
        return self.data.qpos[self._root_qpos + 3 : self._root_qpos + 7]

    def _ctrl_q(self) -> np.ndarray:
        """The last command (rad, (4, 3)), whether or not it has reached the servos."""
        latest = self._queue[-1][1] if self._queue else self._last_command
        return latest.reshape(4, 3).copy()

    def _apply_servo(self, servo_deg: np.ndarray, t_s: float) -> None:
        servo = np.clip(servo_deg, MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1])
        q = np.clip(servo_to_joint(servo, self.calibration), self._ctrl_low, self._ctrl_high)
        self._command(q.reshape(-1), t_s)

    def _sim_time(self, t_s: float) -> float:
        """Emulator time ``t_s`` on the simulation's clock, within the current step (s)."""
        assert self._t0 is not None  # anchored by the _advance before every use
        now = float(self.data.time)
        return min(max(t_s - self._t0, now), now + self.dt)

    def _command(self, q: np.ndarray, t_s: float) -> None:
        """A new command (actuator order): the ctrl now, or ``delay_s`` after its arrival at
        ``t_s`` with servos."""
        q = np.array(q, dtype=float)
        self._last_command = q
        if self._servos is None:
            self.data.ctrl[self.ids.actuators] = q
            return
        self._queue.append((self._sim_time(t_s), q))

    def _servo_rows(self, n: int) -> Tuple[np.ndarray, np.ndarray]:
        """The ctrl of the next ``n`` physics steps through the servo model (12 columns),
        and the slew limiter's output before the deadband; the state is left unchanged
        (:meth:`_servo_steps_done` moves it on)."""
        times = float(self.data.time) + np.arange(n) * self.dt
        if self._queue:
            arrived = np.array([entry[0] for entry in self._queue])
            sent = np.array([entry[1] for entry in self._queue])
            # A command acts from its arrival plus delay_s, inside a step: the fit's
            # replay of the logged commands does the same (one function for both).
            raw = servo_ctrl.step_mean_ctrl(
                arrived, sent, self._commanded, times, self.dt, self._delay_s
            )
        else:
            raw = np.tile(self._commanded, (n, 1))
        limited = servo_ctrl.rate_limit_ctrl(raw, self.dt, self._max_speed, self._slewed)
        return servo_ctrl.deadband_ctrl(limited, self._deadband, self._followed), limited

    def _servo_steps_done(self, rows: np.ndarray, limited: np.ndarray, done: int) -> None:
        """Carry the servo model's state past the ``done`` steps of ``rows`` just taken."""
        if done <= 0:
            return
        self._slewed, self._followed = limited[done - 1].copy(), rows[done - 1].copy()
        # A command no later step's window reaches is the one in force before the queue.
        passed = float(self.data.time) - float(self._delay_s.max()) + 1e-12
        while self._queue and self._queue[0][0] <= passed:
            self._commanded = self._queue.popleft()[1]

    def _joint_angles_at(self, t_s: float) -> np.ndarray:
        """Joint angles (rad, (4, 3)) at emulator time ``t_s`` inside the current step:
        interpolated between this step's state and the next one's, the next step computed
        from a copy of the state and undone (a read changes nothing of the motion)."""
        q0 = self.data.qpos[self.ids.qpos_adr].copy()
        frac = (self._sim_time(t_s) - float(self.data.time)) / self.dt
        if frac <= 1e-9:
            return q0.reshape(4, 3)
        state = np.empty(self._state_size)
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        if self._servos is not None:
            self.data.ctrl[self.ids.actuators] = self._servo_rows(1)[0][0]
        try:
            mujoco.mj_step(self.model, self.data)
            q1 = self.data.qpos[self.ids.qpos_adr].copy()
        except mujoco.FatalError:  # the next real step reports it; read this step's state
            q1 = q0
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        if not np.all(np.isfinite(q1)):
            q1 = q0
        return (q0 + frac * (q1 - q0)).reshape(4, 3)

    def _current_yaw_deg(self) -> float:
        """The base's true yaw (deg), unwrapped from the last path row's."""
        yaw = math.degrees(quat_to_rpy(self._quat())[2])
        self._yaw_deg = unwrap_deg(self._yaw_deg, yaw)
        return self._yaw_deg

    def _record_path(self) -> None:
        """Add a path row when one is due (from the first command, every PATH_PERIOD_S)."""
        elapsed = self._time_before_s + float(self.data.time)
        if self._first_cmd is None or elapsed + 1e-9 < self._next_path_s:
            return
        x, y = (float(v) for v in self.data.qpos[self._root_qpos : self._root_qpos + 2])
        since = elapsed - self._first_cmd[0]
        self._path.append([since, x, y, self._current_yaw_deg()])
        self._next_path_s = self._first_cmd[0] + PATH_PERIOD_S * len(self._path)

    def _mark_command(self) -> None:
        point = (self.elapsed_s, self.distance_x_m)
        if self._first_cmd is None:
            self._first_cmd = point
            self._yaw_deg = math.degrees(quat_to_rpy(self._quat())[2])
            self._next_path_s = point[0]
            self._record_path()
        self._last_cmd = point

    def _reset_state(self) -> None:
        model_lib.reset_to_home(self.model, self.data)
        home = self.data.ctrl[self.ids.actuators].copy()
        self._commanded, self._slewed, self._followed = home, home.copy(), home.copy()
        self._last_command = home.copy()
        self._queue.clear()
        self._home_x = self._good_x = float(self.data.qpos[self._root_qpos])
        self._t0 = None  # anchored by the next timed call

    def _skip(self, gap_s: float) -> None:
        """Leave ``gap_s`` of emulator time unsimulated."""
        self._skipped_s += gap_s
        if self._first_cmd is not None:
            self._skipped_commanded_s += gap_s
        assert self._t0 is not None
        self._t0 += gap_s

    def _end_segment(self, x_m: float) -> None:
        self._distance_before_m += x_m - self._home_x
        self._time_before_s += float(self.data.time)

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
        if n <= 0:
            return
        max_tilt, falls, fallen = self._max_tilt_deg, self._falls, self._fallen
        tilt_sum = 0.0
        z_adr = self._root_qpos + 2
        qpos = self.data.qpos
        give_up = time.perf_counter() + self.max_step_wall_s
        reason: Optional[str] = None
        rows, limited = self._servo_rows(n) if self._servos is not None else (None, None)
        done = 0
        for i in range(n):
            if time.perf_counter() > give_up:
                self._skip((n - i) * self.dt)
                break
            if rows is not None:
                self.data.ctrl[self.ids.actuators] = rows[i]
            try:
                mujoco.mj_step(self.model, self.data)
            except mujoco.FatalError as exc:
                reason = f"MuJoCo error at t = {self.data.time:.3f} s: {exc}"
                break
            done += 1
            self._record_path()
            tilt = tilt_deg(qpos[z_adr + 1 : z_adr + 5])
            height = float(qpos[z_adr])
            max_tilt = max(max_tilt, tilt)
            tilt_sum += tilt
            if not fallen and (tilt > self.fall_tilt_deg or height < self.min_base_height_m):
                fallen, falls = True, falls + 1
            elif fallen and tilt < self.fall_tilt_deg / 2 and height > self.min_base_height_m:
                fallen = False
        if rows is not None and limited is not None:
            self._servo_steps_done(rows, limited, done)
        reason = reason or model_lib.check_simulation(self.data)
        if reason is not None or not math.isfinite(max_tilt):
            self._instabilities += 1
            self._reasons = (self._reasons + [reason or "non-finite tilt"])[-MAX_REASONS:]
            self._end_segment(self._good_x)
            self._reset_state()
            self._t0 = t_s  # resume from home now
            return
        self._max_tilt_deg, self._falls, self._fallen = max_tilt, falls, fallen
        self._tilt_integral += tilt_sum * self.dt
        self._good_x = float(qpos[self._root_qpos])
