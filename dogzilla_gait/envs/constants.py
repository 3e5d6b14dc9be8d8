"""Names in the DOGZILLA S1 MuJoCo model, and their ids looked up once at load time.

After MuJoCo Playground's ``go1_constants.py``: every joint, actuator, site, sensor and body
name lives here, and nothing else in the project hard-codes a MuJoCo id. The leg order is
:data:`dogzilla_gait.policies.kinematics.LEGS` (FL, FR, RL, RR) and the joint order within
a leg is :data:`~dogzilla_gait.policies.kinematics.JOINT_NAMES` (shoulder, thigh, calf), so

    actuator index = 3 * leg.index + joint index

and a ``(N, 4, 3)`` joint trajectory reshaped to ``(N, 12)`` is a ctrl array. The same
order holds for the twelve hinge joints in ``qpos[7:]`` and ``qvel[6:]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping, Sequence, Tuple, Union

import mujoco
import numpy as np

from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.policies.kinematics import JOINT_NAMES as JOINT_KINDS
from dogzilla_gait.policies.kinematics import LEGS, LegLike, get_leg

LEG_NAMES: Tuple[str, ...] = tuple(leg.name for leg in LEGS)
NUM_LEGS = len(LEGS)
JOINTS_PER_LEG = len(JOINT_KINDS)
NUM_ACTUATORS = NUM_LEGS * JOINTS_PER_LEG


def _per_joint(pattern: str) -> Tuple[str, ...]:
    """Names for every (leg, joint) in actuator order, from a ``{leg}``/``{joint}`` pattern."""
    return tuple(pattern.format(leg=leg.name, joint=kind) for leg in LEGS for kind in JOINT_KINDS)


def _per_leg(pattern: str) -> Tuple[str, ...]:
    return tuple(pattern.format(leg=leg.name) for leg in LEGS)


# Bodies, joints, geoms, sites, cameras, keyframes (dogzilla.xml, scene.xml).
ROOT_BODY = "base"
PAYLOAD_BODY = "payload"  # battery, Raspberry Pi and boards, welded to the base
ROOT_JOINT = "root"  # the free joint
LEG_BODIES: Tuple[str, ...] = _per_joint("{leg}_{joint}")  # FL_shoulder, FL_thigh, ...
JOINT_NAMES: Tuple[str, ...] = _per_joint("{leg}_{joint}_joint")
ACTUATOR_NAMES: Tuple[str, ...] = _per_joint("{leg}_{joint}")
FOOT_SITES: Tuple[str, ...] = _per_leg("{leg}_foot")
FOOT_GEOMS: Tuple[str, ...] = _per_leg("{leg}_foot_collision")
BASE_GEOM = "base_collision"
FLOOR_GEOM = "floor"  # scene.xml only
IMU_SITE = "imu"
HOME_KEYFRAME = "home"

# Sensors.
IMU_QUAT_SENSOR = "imu_quat"  # framequat of the imu site, world frame, (w, x, y, z)
GYRO_SENSOR = "imu_gyro"  # rad/s, imu-site frame
ACCELEROMETER_SENSOR = "imu_acc"  # m/s², imu-site frame, includes gravity
BASE_LINVEL_SENSOR = "base_linvel"  # m/s, world frame; evaluation only, no real sensor
JOINT_POS_SENSORS: Tuple[str, ...] = _per_joint("{leg}_{joint}_pos")  # rad
JOINT_VEL_SENSORS: Tuple[str, ...] = _per_joint("{leg}_{joint}_vel")  # rad/s
FOOT_CONTACT_SENSORS: Tuple[str, ...] = _per_leg("{leg}_contact")  # 1.0 while touching


def actuator_index(leg: LegLike, joint: Union[int, str]) -> int:
    """Index of one servo in ctrl / actuator arrays: ``3 * leg.index + joint``.

    Args:
        leg: a :class:`~dogzilla_gait.policies.kinematics.Leg`, its name or its index.
        joint: joint index 0-2 or name (``"shoulder"``, ``"thigh"``, ``"calf"``).
    """
    j = JOINT_KINDS.index(joint) if isinstance(joint, str) else int(joint)
    if not 0 <= j < JOINTS_PER_LEG:
        raise ValueError(f"joint index {joint!r} not in 0-{JOINTS_PER_LEG - 1}")
    return JOINTS_PER_LEG * get_leg(leg).index + j


@dataclass(frozen=True)
class ModelIds:
    """Ids and addresses in one compiled model, in the orders defined above.

    Build it with :func:`lookup_ids` right after loading the model. Index arrays are
    ``int`` numpy arrays so they can index MjModel/MjData arrays directly, e.g.
    ``data.qpos[ids.qpos_adr]`` (12 joint angles, rad) or
    ``data.sensordata[ids.foot_contact_adr]`` (4 contact flags).

    Attributes:
        root_body: the base body.
        payload_body: the body carrying battery and electronics.
        leg_bodies: (12,) shoulder, thigh, calf bodies in actuator order.
        joints: (12,) hinge joint ids in actuator order.
        qpos_adr: (12,) qpos addresses of those joints.
        dof_adr: (12,) qvel addresses of those joints.
        actuators: (12,) actuator ids (equal to 0..11 in this model).
        foot_sites: (4,) foot site ids in LEGS order.
        foot_geoms: (4,) foot collision geom ids in LEGS order.
        base_geom: the base's collision box.
        floor_geom: the floor geom, -1 if the model has none (robot-only XML).
        imu_site: the imu site.
        home_key: the ``home`` keyframe, -1 if the model has none.
        joint_pos_adr: (12,) sensordata addresses of the joint-position sensors.
        joint_vel_adr: (12,) sensordata addresses of the joint-velocity sensors.
        foot_contact_adr: (4,) sensordata addresses of the foot-contact flags.
        sensors: sensordata slice for every named sensor.
    """

    root_body: int
    payload_body: int
    leg_bodies: np.ndarray
    joints: np.ndarray
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuators: np.ndarray
    foot_sites: np.ndarray
    foot_geoms: np.ndarray
    base_geom: int
    floor_geom: int
    imu_site: int
    home_key: int
    joint_pos_adr: np.ndarray
    joint_vel_adr: np.ndarray
    foot_contact_adr: np.ndarray
    sensors: Mapping[str, slice]

    def sensor(self, data: mujoco.MjData, name: str) -> np.ndarray:
        """The reading of the sensor ``name`` (a view into ``data.sensordata``)."""
        return data.sensordata[self.sensors[name]]


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str, required: bool = True) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0 and required:
        kind = obj.name.replace("mjOBJ_", "").lower()
        raise ArtifactError(
            f"the MuJoCo model has no {kind} named {name!r}",
            "load it with dogzilla_gait.envs.model.load_model(), or keep the XML names in "
            "step with dogzilla_gait/envs/constants.py",
        )
    return i


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, names: Sequence[str]) -> np.ndarray:
    return np.array([_id(model, obj, n) for n in names], dtype=int)


def lookup_ids(model: mujoco.MjModel) -> ModelIds:
    """Look every name of this module up in ``model`` (after ``go1_constants.py``).

    Raises:
        ArtifactError: a name is missing, or an actuator does not drive the joint of the
            same index (the ctrl layout would be wrong).
    """
    joints = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, JOINT_NAMES)
    actuators = _ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR_NAMES)
    driven = model.actuator_trnid[actuators, 0]
    if not np.array_equal(driven, joints):
        bad = int(np.flatnonzero(driven != joints)[0])
        raise ArtifactError(
            f"actuator {ACTUATOR_NAMES[bad]!r} does not drive joint {JOINT_NAMES[bad]!r}",
            "fix the <actuator> section of dogzilla.xml",
        )
    sensors = {}
    for i in range(model.nsensor):
        adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
        sensors[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i)] = slice(adr, adr + dim)
    sensor_names = (
        IMU_QUAT_SENSOR,
        GYRO_SENSOR,
        ACCELEROMETER_SENSOR,
        BASE_LINVEL_SENSOR,
        *JOINT_POS_SENSORS,
        *JOINT_VEL_SENSORS,
        *FOOT_CONTACT_SENSORS,
    )
    for name in sensor_names:
        _id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)

    def starts(names: Sequence[str]) -> np.ndarray:
        return np.array([sensors[n].start for n in names], dtype=int)

    return ModelIds(
        root_body=_id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY),
        payload_body=_id(model, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY),
        leg_bodies=_ids(model, mujoco.mjtObj.mjOBJ_BODY, LEG_BODIES),
        joints=joints,
        qpos_adr=model.jnt_qposadr[joints].astype(int),
        dof_adr=model.jnt_dofadr[joints].astype(int),
        actuators=actuators,
        foot_sites=_ids(model, mujoco.mjtObj.mjOBJ_SITE, FOOT_SITES),
        foot_geoms=_ids(model, mujoco.mjtObj.mjOBJ_GEOM, FOOT_GEOMS),
        base_geom=_id(model, mujoco.mjtObj.mjOBJ_GEOM, BASE_GEOM),
        floor_geom=_id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM, required=False),
        imu_site=_id(model, mujoco.mjtObj.mjOBJ_SITE, IMU_SITE),
        home_key=_id(model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEYFRAME, required=False),
        joint_pos_adr=starts(JOINT_POS_SENSORS),
        joint_vel_adr=starts(JOINT_VEL_SENSORS),
        foot_contact_adr=starts(FOOT_CONTACT_SENSORS),
        sensors=MappingProxyType(sensors),
    )
