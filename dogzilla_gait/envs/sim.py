"""The thin simulation layer the env and the evaluator stand on.

Loads the DOGZILLA scene, adds the measurement sensors the cost needs (centre of mass,
foot positions, velocities and touch, body axes, actuator power) through ``MjSpec`` so the
robot model itself stays what the real robot has, and offers the vectorised measurements
over a whole rollout: stability margin, tilt, slip, energy.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Dict, Optional, Tuple

import mujoco
import numpy as np
from mujoco import rollout

from dogzilla_gait.envs import constants, servo_ctrl
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.gait_theory import (
    static_stability_margin,
    static_stability_margin_rows,
)

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
# Warnings that mean the physics can no longer be trusted (MuJoCo may silently reset the
# state on a bad acceleration unless these counters are checked).
_FATAL_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
    mujoco.mjtWarning.mjWARN_INERTIA,
)
_FATAL_INDEX = np.array([int(w) for w in _FATAL_WARNINGS])


BASE_ZAXIS_SENSOR = "env_base_zaxis"  # the base's up axis, world frame (tilt)


def _add_measurement_sensors(spec: mujoco.MjSpec) -> None:
    """Sensors for evaluation only: the real robot has none of these."""
    obj = mujoco.mjtObj
    sensor = mujoco.mjtSensor
    spec.add_sensor(
        name="env_com",
        type=sensor.mjSENS_SUBTREECOM,
        objtype=obj.mjOBJ_BODY,
        objname=constants.ROOT_BODY,
    )
    spec.add_sensor(
        name=BASE_ZAXIS_SENSOR,
        type=sensor.mjSENS_FRAMEZAXIS,
        objtype=obj.mjOBJ_XBODY,  # the body frame (mjOBJ_BODY would be its inertia frame)
        objname=constants.ROOT_BODY,
    )
    # Foot-site positions, then the world-frame velocities of the foot sphere's centre:
    # with the radius they give the velocity of the material point touching the ground
    # (contact_slip_m). Kind by kind, so each kind is one block of sensordata (a view, not
    # a copy, in unpack).
    for kind, sensor_type in (("pos", sensor.mjSENS_FRAMEPOS),
                              ("linvel", sensor.mjSENS_FRAMELINVEL),
                              ("angvel", sensor.mjSENS_FRAMEANGVEL)):  # fmt: skip
        for site_name in constants.FOOT_SITES:
            spec.add_sensor(
                name=f"env_{site_name}_{kind}",
                type=sensor_type,
                objtype=obj.mjOBJ_SITE,
                objname=site_name,
            )
    for actuator in constants.ACTUATOR_NAMES:
        spec.add_sensor(
            name=f"env_{actuator}_force",
            type=sensor.mjSENS_ACTUATORFRC,
            objtype=obj.mjOBJ_ACTUATOR,
            objname=actuator,
        )


class Simulation:
    """The scene with measurement sensors, and vectorised measurements over rollouts.

    Args:
        calibration: the robot's geometry and servos the model is built for (default the
            nominal model; see :func:`~dogzilla_gait.envs.model.load_model`).
        extend_spec: called with the spec before it is compiled, to add to it (e.g. a
            payload body).
    """

    def __init__(
        self,
        calibration: Optional[Calibration] = None,
        extend_spec: Optional[Callable[[mujoco.MjSpec], None]] = None,
    ) -> None:
        spec = model_lib.load_spec()
        model_lib.prepare_spec(spec, calibration)
        _add_measurement_sensors(spec)
        if extend_spec is not None:
            extend_spec(spec)
        self.model = spec.compile()
        if calibration is not None and calibration.servos is not None:
            model_lib.set_servos(self.model, calibration.servos)
        self.base_body_id = mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, constants.ROOT_BODY
        )
        self.home_key_id = mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_KEY, constants.HOME_KEYFRAME
        )
        self.home_ctrl = self.model.key_ctrl[self.home_key_id].copy()
        self.state_size = mujoco.mj_stateSize(self.model, STATE_SPEC)
        self.qpos_offset = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME)
        self._slices = self._sensor_slices()
        self._row_block, self._row_slices = self._transposed_block(self._slices)
        self.total_mass_kg = float(self.model.body_subtreemass[self.base_body_id])
        foot_geoms = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in constants.FOOT_GEOMS
        ]
        self.foot_radius_m = self.model.geom_size[foot_geoms, 0].copy()  # spheres
        self._rollout = rollout.Rollout(nthread=0)  # steps on the calling thread

    def _sensor_slices(self) -> Dict[str, Any]:
        m = self.model

        def sl(name: str) -> slice:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if i < 0:
                raise KeyError(f"sensor {name} missing from the model")
            adr, dim = int(m.sensor_adr[i]), int(m.sensor_dim[i])
            return slice(adr, adr + dim)

        def cat(names) -> Any:
            """The sensors' columns: a slice when they are one block (a view, no copy)."""
            index = np.concatenate([np.arange(sl(n).start, sl(n).stop) for n in names])
            if np.array_equal(index, np.arange(index[0], index[0] + len(index))):
                return slice(int(index[0]), int(index[0]) + len(index))
            return index

        return {
            "com": sl("env_com"),
            "quat": sl(constants.IMU_QUAT_SENSOR),
            "zaxis": sl(BASE_ZAXIS_SENSOR),
            "gyro": sl(constants.GYRO_SENSOR),
            "feet": cat([f"env_{s}_pos" for s in constants.FOOT_SITES]),
            "feet_linvel": cat([f"env_{s}_linvel" for s in constants.FOOT_SITES]),
            "feet_angvel": cat([f"env_{s}_angvel" for s in constants.FOOT_SITES]),
            "contacts": cat(constants.FOOT_CONTACT_SENSORS),
            "force": cat([f"env_{a}_force" for a in constants.ACTUATOR_NAMES]),
            "vel": cat(constants.JOINT_VEL_SENSORS),
        }

    @staticmethod
    def _transposed_block(slices: Dict[str, Any]) -> Tuple[slice, Dict[str, Any]]:
        """The span of sensor columns :meth:`unpack_rows` transposes (all it needs but the
        IMU's quaternion and gyro, which lie apart), and each block's place in it."""
        names = ("com", "zaxis", "feet", "feet_linvel", "feet_angvel", "contacts", "force", "vel")

        def columns(block: Any) -> np.ndarray:
            return np.arange(block.start, block.stop) if isinstance(block, slice) else block

        lo = min(int(columns(slices[k]).min()) for k in names)
        hi = max(int(columns(slices[k]).max()) for k in names) + 1

        def shift(block: Any) -> Any:
            return (
                slice(block.start - lo, block.stop - lo) if isinstance(block, slice) else block - lo
            )

        return slice(lo, hi), {k: shift(slices[k]) for k in names}

    # --- state -------------------------------------------------------------------------
    def reset_home(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Reset to the ``home`` keyframe (standing, ctrl at the home angles)."""
        mujoco.mj_resetDataKeyframe(model, data, self.home_key_id)
        mujoco.mj_forward(model, data)

    def get_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """The full physics state vector (what ``mujoco.rollout`` starts from)."""
        state = np.empty(self.state_size)
        mujoco.mj_getState(model, data, state, STATE_SPEC)
        return state

    def set_state(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: np.ndarray,
        ctrl: Optional[np.ndarray],
    ) -> None:
        """Load a state vector (and the ctrl in force) into ``data`` and recompute."""
        mujoco.mj_setState(model, data, state, STATE_SPEC)
        if ctrl is not None:
            data.ctrl[:] = ctrl
        mujoco.mj_forward(model, data)

    def rollout(
        self, model: mujoco.MjModel, data: mujoco.MjData, state0: np.ndarray, ctrl: np.ndarray
    ) -> Tuple[np.ndarray, np.ndarray]:
        """Step ``ctrl`` (one row per physics step) from ``state0`` in MuJoCo's C loop.

        ``data`` is the scratch MuJoCo steps in (its ``qacc_warmstart`` starts the solver,
        so the rollout continues exactly as ``mj_step`` would from ``data``).

        Returns:
            ``(states, sensordata)`` after every step, ``(n, nstate)`` and ``(n, nsensor)``.
        """
        n = len(ctrl)
        states = np.empty((1, n, self.state_size))
        sensors = np.empty((1, n, model.nsensordata))
        # The checked wrapper re-validates shapes and builds a thread pool per call, which
        # costs several per cent of a cycle: the arrays here are made to the exact layout.
        self._rollout.rollout(
            [model],
            [data],
            state0[None],
            np.ascontiguousarray(ctrl, dtype=float)[None],
            control_spec=mujoco.mjtState.mjSTATE_CTRL.value,
            skip_checks=True,
            nstep=n,
            initial_warmstart=data.qacc_warmstart[None].copy(),
            state=states,
            sensordata=sensors,
        )
        return states[0], sensors[0]

    @staticmethod
    def warning_counts(data: mujoco.MjData) -> np.ndarray:
        """Counters of the fatal MuJoCo warnings."""
        return data.warning.number[_FATAL_INDEX]  # one array read (a closed loop asks per tick)

    def instability(
        self, data: mujoco.MjData, counts_before: np.ndarray, states: np.ndarray
    ) -> Optional[str]:
        """Why a rollout cannot be trusted (NaN, MuJoCo warning), or None.

        ``states`` are the rows stepped since the warning counters were last cleared (the
        C rollout clears them when it starts; ``mj_resetData`` does).
        """
        # Plain Python (a few dozen numbers), the common case first: no warning counted
        # (any counter, so a non-fatal one only sends the check the long way) and a finite
        # last row. A NaN or inf in an earlier row's positions or velocities is caught by
        # the next mj_step's own check, which counts a fatal warning (an actuator state
        # feeds the forces, so its NaN shows as a bad acceleration): nothing to search.
        if not any(data.warning.number.tolist()) and math.isfinite(sum(states[-1].tolist())):
            return None
        # One pass: a NaN or inf anywhere makes the sum non-finite (a finite sum proves
        # every entry finite; only a sum that overflowed needs the entry-by-entry check).
        if not math.isfinite(np.add.reduce(states, axis=None)) and not np.isfinite(states).all():
            return "nan_state"
        grown = self.warning_counts(data) - counts_before
        if not grown.any():
            return None
        for warning, count in zip(_FATAL_WARNINGS, grown):
            if count > 0:
                return f"mujoco_warning:{warning.name}"
        return None

    # --- measurements over a rollout (vectorised over steps) --------------------------
    def base_position(self, states: np.ndarray) -> np.ndarray:
        """Base position (m, world), ``(..., 3)``, from state vectors ``(..., nstate)``."""
        return states[..., self.qpos_offset : self.qpos_offset + 3]

    def yaw(self, states: np.ndarray) -> np.ndarray:
        """Heading of the base (rad), ``(...)``, from the free joint's quaternion."""
        q = states[..., self.qpos_offset + 3 : self.qpos_offset + 7]
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def base_pose(self, state: np.ndarray) -> Tuple[float, float, float]:
        """Base x, y (m, world) and heading (rad) of one state vector, in plain floats (the
        same numbers as :meth:`base_position` and :meth:`yaw`, without numpy's per-call
        cost on a handful of scalars)."""
        x, y, _, w, qx, qy, qz = state[self.qpos_offset : self.qpos_offset + 7].tolist()
        return x, y, heading_rad(w, qx, qy, qz)

    @staticmethod
    def roll_pitch(quat: Any) -> Tuple[float, float]:
        """Roll and pitch (rad) of a (w, x, y, z) quaternion, as the IMU reports them."""
        w, x, y, z = quat.tolist() if isinstance(quat, np.ndarray) else (float(v) for v in quat)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        return roll, pitch

    def quat(self, sensors: np.ndarray) -> np.ndarray:
        """The IMU's (w, x, y, z) quaternion of one sensordata row, ``(4,)`` (a view: the
        value :meth:`unpack` gives, without building its other arrays)."""
        return sensors[self._slices["quat"]]

    def unpack(self, sensors: np.ndarray) -> Dict[str, np.ndarray]:
        """Split a ``(n, nsensordata)`` rollout into named arrays."""
        s = self._slices
        n = len(sensors)
        return {
            "com": sensors[:, s["com"]],
            "quat": sensors[:, s["quat"]],
            "up_z": sensors[:, s["zaxis"]][:, 2],
            "gyro": sensors[:, s["gyro"]],
            "feet": sensors[:, s["feet"]].reshape(n, -1, 3),
            "feet_linvel": sensors[:, s["feet_linvel"]].reshape(n, -1, 3),
            "feet_angvel": sensors[:, s["feet_angvel"]].reshape(n, -1, 3),
            "contacts": sensors[:, s["contacts"]] > 0,
            "actuator_force": sensors[:, s["force"]],
            "joint_vel": sensors[:, s["vel"]],
        }

    def unpack_rows(self, sensors: np.ndarray) -> Dict[str, np.ndarray]:
        """:meth:`unpack`'s arrays with the samples on the last axis: ``up_z`` ``(n,)``,
        ``feet`` ``(k, 3, n)``, the others ``(columns, n)``.

        One transposed copy of the rollout's ``(n, nsensordata)`` rows (the span of the
        columns used), after which every array below is contiguous along the samples: the
        whole-cycle passes of the metrics then run several times faster than on the rows'
        strided columns. ``quat`` and ``gyro`` (4 and 3 columns apart from the rest) are a
        transposed view and a transposed copy of their own.
        """
        t = sensors[:, self._row_block].T.copy()
        s = self._row_slices
        n = len(sensors)
        return {
            "com": t[s["com"]],
            "quat": sensors[:, self._slices["quat"]].T,
            "up_z": t[s["zaxis"]][2],
            "gyro": sensors[:, self._slices["gyro"]].T.copy(),  # summed along the samples
            "feet": t[s["feet"]].reshape(-1, 3, n),
            "feet_linvel": t[s["feet_linvel"]].reshape(-1, 3, n),
            "feet_angvel": t[s["feet_angvel"]].reshape(-1, 3, n),
            "contacts": t[s["contacts"]] > 0,
            "actuator_force": t[s["force"]],
            "joint_vel": t[s["vel"]],
        }

    @staticmethod
    def stability_margins_rows(r: Dict[str, np.ndarray]) -> np.ndarray:
        """:meth:`stability_margins` of :meth:`unpack_rows`' arrays, ``(n,)`` m."""
        com, feet = r["com"], r["feet"]
        return static_stability_margin_rows(com[0], com[1], feet[:, 0], feet[:, 1], r["contacts"])

    def foot_slip_rows_m(self, r: Dict[str, np.ndarray], dt: float) -> np.ndarray:
        """Sliding distance of each foot's contact point over a rollout (m), ``(n_feet,)``,
        from :meth:`unpack_rows`' arrays.

        See :func:`contact_slip_m`; the floor is the plane z = 0, so its normal is world z
        and a foot centre's height above it is its z.
        """
        v, w = r["feet_linvel"], r["feet_angvel"]
        depth = _contact_depth_m(self.foot_radius_m[:, None], r["feet"][:, 2])
        return _flat_floor_slip_m(v[:, 0], v[:, 1], w[:, 0], w[:, 1], depth, r["contacts"], dt)

    @staticmethod
    def stability_margins(s: Dict[str, np.ndarray]) -> np.ndarray:
        """Static stability margin (m) at every step from COM and the feet in contact."""
        return static_stability_margin(s["com"][:, :2], s["feet"][..., :2], s["contacts"])

    def tracking_camera(self, model: mujoco.MjModel) -> mujoco.MjvCamera:
        """A camera that follows the base from the front-left."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        cam.trackbodyid = self.base_body_id
        cam.distance = 0.6
        cam.azimuth = 135.0
        cam.elevation = -20.0
        return cam


def heading_rad(w: float, x: float, y: float, z: float) -> float:
    """Heading (rad, the ZYX Euler yaw) of a (w, x, y, z) quaternion, in plain floats."""
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def contact_slip_m(
    centre_vel_mps: np.ndarray,
    ang_vel_radps: np.ndarray,
    radius_m: Any,
    loaded: np.ndarray,
    dt_s: float,
    normal: Any = (0.0, 0.0, 1.0),
    centre_height_m: Optional[np.ndarray] = None,
) -> np.ndarray:
    """How far each sphere foot slides at its contact point (m), vectorised over steps.

    The contact point of a sphere of radius r on a surface of unit normal n lies d below
    its centre c (d = r for a rigid contact; MuJoCo's soft contact sinks the sphere to a
    centre height h < r and puts the point midway through the overlap, d = (r + h) / 2).
    The body's material point there moves at v_p = v + ω × (-d·n); its tangential part
    v_t = v_p - (v_p·n)·n is the sliding velocity: zero while the foot rolls or pivots
    without sliding, whatever the centre does. Slip is ∫|v_t| dt over the steps in which
    the foot is loaded (in contact with the ground).

    Args:
        centre_vel_mps: linear velocity of each sphere's centre, world frame, ``(n, k, 3)``.
        ang_vel_radps: angular velocity of each foot, world frame, ``(n, k, 3)``.
        radius_m: sphere radius, scalar or ``(k,)``.
        loaded: bool ``(n, k)``, feet carrying load at each step.
        dt_s: step length, s.
        normal: unit surface normal, ``(3,)`` (world z for a flat floor).
        centre_height_m: height of each centre above the surface, ``(n, k)``; None takes
            the rigid contact point (d = r).

    Returns:
        Sliding distance per foot, ``(k,)``, m.
    """
    n = np.asarray(normal, dtype=float)
    loaded = np.asarray(loaded, dtype=bool)
    depth = np.asarray(radius_m, dtype=float)
    if centre_height_m is not None:
        depth = _contact_depth_m(depth, centre_height_m)
    v, w = centre_vel_mps, ang_vel_radps
    if n[0] == 0.0 and n[1] == 0.0 and n[2] == 1.0:
        # The flat floor (every env step): the same numbers as the products below, in
        # fewer array passes; samples moved to the last axis, where the sum runs.
        vx, vy, wx, wy = (np.moveaxis(u[..., c], 0, -1) for u in (v, w) for c in (0, 1))
        depth = np.moveaxis(np.broadcast_to(depth, loaded.shape), 0, -1)
        return _flat_floor_slip_m(vx, vy, wx, wy, depth, np.moveaxis(loaded, 0, -1), dt_s)
    # As matrix products (one call each, cheaper than np.cross): ω × n = ω @ [n]x, and
    # the tangential part of a vector u is u @ (I - n nᵀ); ω × n is tangential already.
    n_cross = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    tangent = np.eye(3) - np.outer(n, n)
    sliding = v @ tangent - np.broadcast_to(depth, loaded.shape)[..., None] * (w @ n_cross)
    speed = np.sqrt(np.einsum("...i,...i->...", sliding, sliding))
    return np.add.reduce(np.where(loaded, speed, 0.0), axis=0) * dt_s


def _contact_depth_m(radius_m: Any, centre_height_m: np.ndarray) -> np.ndarray:
    """How far below a sphere's centre its contact point lies, (r + min(h, r)) / 2 (m)."""
    depth = np.minimum(centre_height_m, radius_m)
    depth += radius_m
    depth *= 0.5
    return depth


def _flat_floor_slip_m(vx, vy, wx, wy, depth, loaded, dt_s: float) -> np.ndarray:
    """:func:`contact_slip_m` on the floor z = 0, samples on the last axis.

    ω × z = (ω_y, -ω_x, 0) and the tangential part is the x-y part, so the contact point
    slides at (v_x - d·ω_y, v_y + d·ω_x). Each argument is ``(..., n)``; the sum over the
    loaded samples is ``(...)``.
    """
    slide_x = depth * wy
    np.subtract(vx, slide_x, out=slide_x)
    slide_y = depth * wx
    slide_y += vy
    slide_x *= slide_x
    slide_y *= slide_y
    slide_x += slide_y
    speed = np.sqrt(slide_x, out=slide_x)
    # np.where and a plain sum: a reduction with where= takes numpy's slow path
    return np.add.reduce(np.where(loaded, speed, 0.0), axis=-1) * dt_s


def rate_limit(ctrl: np.ndarray, dt: float, max_speed: float, start: np.ndarray) -> np.ndarray:
    """Limit how fast targets change (rad/s) starting from ``start``."""
    return servo_ctrl.rate_limit_ctrl(ctrl, dt, max_speed, start)
