"""Loading the DOGZILLA S1 MuJoCo model, and the servo layer the env applies to it.

The model (``assets/dogzilla/``) is described in its README: geometry from
:mod:`dogzilla_gait.policies.kinematics`, masses from the Yahboom URDF plus the measured
total of 0.875 kg, and twelve position servos with a 0.44 N·m torque limit whose speed
limit (≈10.5 rad/s) comes from back-EMF damping.

What the real robot adds on top of the physics: pure array functions (in
:mod:`dogzilla_gait.envs.servo_ctrl`) that the env applies to a
precomputed ctrl trajectory of shape ``(n_steps, 12)`` (one row per physics step,
actuator order of :mod:`dogzilla_gait.envs.constants`):

- :func:`~.servo_ctrl.delay_ctrl`: command latency (serial link, STM32, servo bus);
- :func:`~.servo_ctrl.rate_limit_ctrl`: a slew limit on the commanded angle;
- :func:`~.servo_ctrl.deadband_ctrl`: a deadband, the command moving that far before the
  servo follows;
- :func:`~.servo_ctrl.servo_ctrl`: the three of them with one calibration's servo parameters;
- :func:`~.servo_ctrl.step_mean_ctrl`: commands sent at arbitrary times as a per-step
  trajectory.

Per-episode randomisation and disturbances are :mod:`dogzilla_gait.envs.randomization`'s.

A calibration's ``servos`` section (:class:`~dogzilla_gait.policies.calibration_data.Servos`)
sets the native terms in the model (:func:`set_servos`: kp, kv, damping, frictionloss,
armature) and gives the ctrl path its delay, speed limit and deadband.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Dict, Optional, Tuple, Union

import mujoco
import numpy as np

from dogzilla_gait.envs import constants as consts
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.policies import kinematics as kin_lib
from dogzilla_gait.policies.calibration_data import STANCE_MM, Calibration, Servos
from dogzilla_gait.policies.gait_file import MODEL_XML

ASSET_DIR = MODEL_XML.parent  # the robot model's folder, named once (gait_file.MODEL_XML)
SCENE_XML = ASSET_DIR / "scene.xml"

PathLike = Union[str, Path]
Range = Tuple[float, float]


# ---------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------
def load_spec(xml_path: Optional[PathLike] = None) -> mujoco.MjSpec:
    """Parse an MJCF file (the scene by default) into an editable :class:`mujoco.MjSpec`.

    Raises:
        ArtifactError: the file is missing or does not parse.
    """
    path = Path(xml_path) if xml_path is not None else SCENE_XML
    if not path.is_file():
        raise ArtifactError(f"MuJoCo model {path} not found", "reinstall dogzilla-gait[sim]")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:  # MuJoCo reports parse errors as ValueError
        raise ArtifactError(f"cannot parse {path}: {exc}", "fix the XML") from exc


def load_model(
    xml_path: Optional[PathLike] = None,
    calibration: Optional[Calibration] = None,
    lifted: bool = False,
) -> mujoco.MjModel:
    """Compile the scene (robot on a floor) or another MJCF file into an MjModel.

    Args:
        xml_path: MJCF file, the scene by default.
        calibration: a robot's measured geometry and servo zero; the model is rebuilt for
            it by :func:`apply_calibration` (None or the defaults: the XML as it is).
        lifted: hold the base in the air (:func:`lift`), legs free: the robot on a stand.

    The calibration's servo section, if any, sets the servos' native terms
    (:func:`set_servos`); its delay, speed limit and deadband are the ctrl path's
    (:func:`servo_ctrl`).

    Raises:
        ArtifactError: the file is missing or does not compile.
    """
    spec = load_spec(xml_path)
    prepare_spec(spec, calibration, lifted)
    try:
        model = spec.compile()
    except ValueError as exc:
        path = xml_path if xml_path is not None else SCENE_XML
        raise ArtifactError(f"cannot compile {path}: {exc}", "fix the XML") from exc
    if calibration is not None and calibration.servos is not None:
        set_servos(model, calibration.servos)
    return model


def prepare_spec(
    spec: mujoco.MjSpec, calibration: Optional[Calibration] = None, lifted: bool = False
) -> None:
    """Edit ``spec`` for a calibration's geometry and for a robot on a stand (in place)."""
    if calibration is not None and not calibration.kinematics.is_default():
        apply_calibration(spec, calibration)
    if lifted:
        lift(spec)


def servo_arrays(servos: Servos, key: str) -> np.ndarray:
    """One servo parameter per actuator, ``(12,)`` in actuator order."""
    return np.tile(servos.per_joint(key), consts.NUM_LEGS)


def set_servos(
    model: mujoco.MjModel,
    servos: Servos,
    overrides: Optional[Dict[str, np.ndarray]] = None,
) -> None:
    """Write the native servo terms into ``model`` in place.

    Position actuator ``force = kp·(ctrl − q) − kv·q̇`` (``gainprm[0] = kp``, ``biasprm[1]
    = −kp``, ``biasprm[2] = −kv``); the joint's ``damping``, ``frictionloss`` and
    ``armature``. ``overrides`` maps a key to a ``(12,)`` array that replaces the
    calibration's (the fit's candidates). ``mj_setConst`` refreshes the derived constants.
    """
    ids = consts.lookup_ids(model)

    def value(key: str) -> np.ndarray:
        if overrides is not None and key in overrides:
            return np.asarray(overrides[key], dtype=float)
        return servo_arrays(servos, key)

    kp = value("kp")
    model.actuator_gainprm[ids.actuators, 0] = kp
    model.actuator_biasprm[ids.actuators, 1] = -kp
    model.actuator_biasprm[ids.actuators, 2] = -value("kv")
    model.dof_damping[ids.dof_adr] = value("damping")
    model.dof_frictionloss[ids.dof_adr] = value("frictionloss")
    model.dof_armature[ids.dof_adr] = value("armature")
    mujoco.mj_setConst(model, mujoco.MjData(model))


def apply_calibration(spec: mujoco.MjSpec, calibration: Calibration) -> None:
    """Rebuild the legs of ``spec`` in place for a calibration.

    Segment lengths become body positions (thigh joint L1 out of the shoulder axis, calf
    joint L2 below the thigh joint, foot site, foot sphere and visual capsules L3 below
    the calf joint); joint ranges become MOTOR_LIMIT through the calibration's servo zero
    (the actuators inherit them); the ``home`` keyframe is the stance (0, 0, 105) mm of
    the leg frame solved by the inverse kinematics of this geometry.
    """
    kin = calibration.kinematics
    g = kin.geometry
    for leg in kin_lib.LEGS:
        thigh = spec.body(consts.LEG_BODIES[consts.actuator_index(leg, "thigh")])
        thigh.pos = [0.0, leg.side * g.l1_m, 0.0]
        for geom in thigh.geoms:
            if geom.type == mujoco.mjtGeom.mjGEOM_CAPSULE:
                geom.fromto = [0.0, 0.0, 0.0, 0.0, 0.0, -g.l2_m]
        calf = spec.body(consts.LEG_BODIES[consts.actuator_index(leg, "calf")])
        calf.pos = [0.0, 0.0, -g.l2_m]
        for geom in calf.geoms:
            if geom.type == mujoco.mjtGeom.mjGEOM_CAPSULE:
                geom.fromto = [0.0, 0.0, 0.0, 0.0, 0.0, -g.l3_m]
            elif geom.type == mujoco.mjtGeom.mjGEOM_SPHERE:
                geom.pos = [0.0, 0.0, -g.l3_m]
        for site in calf.sites:
            site.pos = [0.0, 0.0, -g.l3_m]
    limits = kin.joint_limits_rad
    for index, name in enumerate(consts.JOINT_NAMES):
        spec.joint(name).range = limits[index % consts.JOINTS_PER_LEG]
    stance = kin_lib.leg_frame_to_body(np.tile(STANCE_MM, (consts.NUM_LEGS, 1)), None, g)
    q = kin_lib.joint_angles_all(stance, geometry=g).reshape(-1)
    for key in spec.keys:
        if key.name == consts.HOME_KEYFRAME:
            qpos = np.array(key.qpos, dtype=float)
            qpos[7:] = q
            key.qpos = qpos
            key.ctrl = q.copy()


LIFT_HEIGHT_M = 0.3  # base frame above the floor on the stand: the feet never touch it


def lift(spec: mujoco.MjSpec, height_m: float = LIFT_HEIGHT_M) -> None:
    """Weld the base to the world at ``height_m`` (the robot on a stand, legs free).

    The free joint stays (so the state layout, the IMU and the base position read the
    same as on the floor); a weld equality holds the base where the ``home`` keyframe
    puts it.
    """
    spec.body(consts.ROOT_BODY).pos = [0.0, 0.0, height_m]
    for key in spec.keys:
        qpos = np.array(key.qpos, dtype=float)
        if qpos.size:
            qpos[2] = height_m
            key.qpos = qpos
    weld = spec.add_equality(
        type=mujoco.mjtEq.mjEQ_WELD, name1=consts.ROOT_BODY, objtype=mujoco.mjtObj.mjOBJ_BODY
    )
    # anchor (3), pose of the world in the base frame (pos 3, quat 4), torque scale.
    weld.data = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -height_m, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])


# ---------------------------------------------------------------------------------------
# Rough floor
# ---------------------------------------------------------------------------------------
ROUGH_FLOOR_HFIELD = "rough_floor"
ROUGH_FLOOR_SAMPLES = 300  # height samples per side
ROUGH_FLOOR_CELL_M = 0.02  # between samples: bumps of ~0.1 m width are resolved
ROUGH_FLOOR_MAX_BUMP_M = 0.030  # the largest peak-to-valley height the field can hold
ROUGH_FLOOR_CORRELATION_M = 0.03  # Gaussian low-pass radius of the bumps (~0.1 m wide)
ROUGH_FLOOR_FLAT_RADIUS_M = 0.15  # flat around the start: the feet stand within 0.093 m
ROUGH_FLOOR_RAMP_M = 0.15  # from flat to fully rough over this distance
ROUGH_FLOOR_BASE_M = 0.05  # solid thickness below the lowest point


def rough_floor_half_size_m() -> float:
    """Half the side of the square the rough floor covers, m (2.99 m: centred on the start)."""
    return 0.5 * (ROUGH_FLOOR_SAMPLES - 1) * ROUGH_FLOOR_CELL_M


def add_rough_floor(spec: mujoco.MjSpec) -> None:
    """Turn the scene's floor plane into a height field (in place), flat at z = 0.

    The floor geom keeps its name, material, friction and contact bits (and its id), so
    everything that looks up the floor finds the field. The field is a square of
    :func:`rough_floor_half_size_m` around the start; its surface is at
    ``z = -M + 2M·data`` for the normalised samples ``data`` in [0, 1] (M =
    :data:`ROUGH_FLOOR_MAX_BUMP_M`), so heights within ±M fit and data 0.5 is the plane
    z = 0. :func:`set_floor_heights` writes the heights into the compiled model.
    """
    n = ROUGH_FLOOR_SAMPLES
    half = rough_floor_half_size_m()
    top = ROUGH_FLOOR_MAX_BUMP_M
    hfield = spec.add_hfield(
        name=ROUGH_FLOOR_HFIELD, nrow=n, ncol=n, size=[half, half, 2.0 * top, ROUGH_FLOOR_BASE_M]
    )
    # The compiler rescales given samples to [0, 1]; the real heights come after it.
    hfield.userdata = np.linspace(0.0, 1.0, n * n).tolist()
    floor = spec.geom(consts.FLOOR_GEOM)
    floor.type = mujoco.mjtGeom.mjGEOM_HFIELD
    floor.hfieldname = ROUGH_FLOOR_HFIELD
    floor.pos = [0.0, 0.0, -top]


def rough_floor_id(model: mujoco.MjModel) -> int:
    """Id of the rough floor's height field, -1 if the model's floor is the plane."""
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_HFIELD, ROUGH_FLOOR_HFIELD)


@functools.lru_cache(maxsize=4)
def _low_pass(n: int, cell_m: float, radius_m: float) -> np.ndarray:
    """The Gaussian low-pass of radius ``radius_m`` on an ``n``-by-``n`` grid, rfft2 layout."""
    k = 2.0 * np.pi * np.fft.fftfreq(n, d=cell_m)
    k_half = 2.0 * np.pi * np.fft.rfftfreq(n, d=cell_m)
    return np.exp(-0.5 * (k[:, None] ** 2 + k_half[None, :] ** 2) * radius_m**2)


def rough_floor_heights(bump_m: float, seed: int) -> np.ndarray:
    """A random bumpy floor whose peak-to-valley height is ``bump_m`` (a pure function).

    White noise on the :data:`ROUGH_FLOOR_SAMPLES`-square grid, low-passed by a Gaussian
    of radius :data:`ROUGH_FLOOR_CORRELATION_M` (bumps about 0.1 m across), squashed by
    ``tanh(1.5·f/σ)`` so most of the floor lies near the top or the bottom of the band
    (the bumps are as high as their name, not only the rare extremes), faded to zero
    within :data:`ROUGH_FLOOR_FLAT_RADIUS_M` of the start by a smoothstep over
    :data:`ROUGH_FLOOR_RAMP_M` (the ``home`` stance stands on z = 0), and scaled so
    max - min = ``bump_m`` exactly. The flat start lies between the lowest and the highest
    point, so no height is farther than ``bump_m`` from z = 0.

    Args:
        bump_m: peak-to-valley height, m, in [0, ROUGH_FLOOR_MAX_BUMP_M].
        seed: seed of the field's own generator (one seed, one floor).

    Returns:
        ``(n, n)`` heights, m, in the layout of :func:`set_floor_heights`.
    """
    n = ROUGH_FLOOR_SAMPLES
    if not 0.0 <= bump_m <= ROUGH_FLOOR_MAX_BUMP_M:
        raise ValueError(f"bump_m = {bump_m} is outside [0, {ROUGH_FLOOR_MAX_BUMP_M}] m")
    if bump_m == 0.0:
        return np.zeros((n, n))
    noise = np.random.default_rng(seed).standard_normal((n, n))
    kernel = _low_pass(n, ROUGH_FLOOR_CELL_M, ROUGH_FLOOR_CORRELATION_M)
    field = np.fft.irfft2(np.fft.rfft2(noise) * kernel, s=(n, n))
    field = np.tanh(1.5 * field / field.std())
    heights = field * _flat_start_fade(n, rough_floor_half_size_m())
    return heights * (bump_m / (heights.max() - heights.min()))


@functools.lru_cache(maxsize=4)
def _flat_start_fade(n: int, half_size_m: float) -> np.ndarray:
    """The factor 0 within ROUGH_FLOOR_FLAT_RADIUS_M of the start, rising by a smoothstep
    over ROUGH_FLOOR_RAMP_M to 1, on the ``n``-square grid (read-only: shared)."""
    axis = np.linspace(-half_size_m, half_size_m, n)
    r = np.hypot(axis[None, :], axis[:, None])
    s = np.clip((r - ROUGH_FLOOR_FLAT_RADIUS_M) / ROUGH_FLOOR_RAMP_M, 0.0, 1.0)
    fade = s * s * (3.0 - 2.0 * s)
    fade.setflags(write=False)
    return fade


def set_floor_heights(model: mujoco.MjModel, heights_m: np.ndarray) -> None:
    """Write floor heights into the rough floor's height field (in place).

    The physics reads ``model.hfield_data`` at every collision, so this is all a new floor
    needs before the episode (a renderer made afterwards shows it; one made before needs
    ``mujoco.mjr_uploadHField``).

    Args:
        model: a model built with :func:`add_rough_floor`.
        heights_m: ``(ROUGH_FLOOR_SAMPLES, ROUGH_FLOOR_SAMPLES)`` heights above z = 0, m,
            row i at y_i and column j at x_j, both running from -half to +half size.

    Raises:
        ValueError: the model has no rough floor, or a height leaves ±ROUGH_FLOOR_MAX_BUMP_M.
    """
    hfield = rough_floor_id(model)
    n = ROUGH_FLOOR_SAMPLES
    heights = np.asarray(heights_m, dtype=float)
    if hfield < 0 or heights.shape != (n, n):
        raise ValueError(f"need a model with a rough floor and ({n}, {n}) heights")
    top = ROUGH_FLOOR_MAX_BUMP_M
    if heights.size and np.max(np.abs(heights)) > top + 1e-12:
        raise ValueError(f"floor heights beyond ±{top} m do not fit the height field")
    start = int(model.hfield_adr[hfield])
    model.hfield_data[start : start + n * n] = (0.5 + 0.5 * heights / top).reshape(-1)


def load_fixed_base_model(
    base_height_m: float = 0.3, xml_path: Optional[PathLike] = None
) -> mujoco.MjModel:
    """The same robot with its free joint removed: the base is fixed in the air.

    For servo bench tests (step responses with the legs hanging free). Compiled from the
    same XML through MjSpec, so servos, masses and ranges are the ones of the free robot.
    Keyframes keep only their joint part (``qpos[7:]`` of the free robot).

    Args:
        base_height_m: height of the base frame above the floor (m); 0.3 m keeps the
            legs clear of it in every pose.
        xml_path: MJCF file, the scene by default.
    """
    spec = load_spec(xml_path)
    spec.delete(spec.joint(consts.ROOT_JOINT))
    spec.body(consts.ROOT_BODY).pos = [0.0, 0.0, base_height_m]
    for key in spec.keys:
        qpos = list(key.qpos)
        if qpos:
            key.qpos = qpos[7:]
        qvel = list(key.qvel)
        if qvel:
            key.qvel = qvel[6:]
    return spec.compile()


def home_key_id(model: mujoco.MjModel) -> int:
    """Id of the ``home`` keyframe.

    Raises:
        ArtifactError: the model has no such keyframe.
    """
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, consts.HOME_KEYFRAME)
    if key < 0:
        raise ArtifactError(
            f"the MuJoCo model has no {consts.HOME_KEYFRAME!r} keyframe",
            "use the packaged scene.xml",
        )
    return key


def home_ctrl(model: mujoco.MjModel) -> np.ndarray:
    """Servo targets of the ``home`` stance (rad, (12,), actuator order); a copy."""
    return model.key_ctrl[home_key_id(model)].copy()


def reset_to_home(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Reset ``data`` to the ``home`` keyframe (standing, feet touching) and run forward."""
    mujoco.mj_resetDataKeyframe(model, data, home_key_id(model))
    mujoco.mj_forward(model, data)


def check_simulation(data: mujoco.MjData) -> Optional[str]:
    """Why the simulation can no longer be trusted, or None if it is healthy.

    Looks at MuJoCo's warning counters (``data.warning``: bad qpos/qvel/qacc/ctrl,
    contact or constraint buffers full, singular inertia) and for non-finite ``qpos`` or
    ``qvel``. The env ends the episode (truncation) when this returns a reason.
    """
    for i in range(int(mujoco.mjtWarning.mjNWARNING)):
        count = int(data.warning[i].number)
        if count:
            name = mujoco.mjtWarning(i).name
            return (
                f"MuJoCo warning {name} ({count}x, info {int(data.warning[i].lastinfo)}) "
                f"at t = {data.time:.3f} s"
            )
    for field in ("qpos", "qvel"):
        values = getattr(data, field)
        if not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            return f"non-finite {field}[{bad}] at t = {data.time:.3f} s"
    return None
