"""Tests of the DOGZILLA S1 MuJoCo model and the sim-to-real helpers (after Menagerie's).

Expected values come from outside the code under test: the kinematics module (tested on
its own against the thesis), MuJoCo's own site positions, contacts and warning counters,
the measured mass, the servo datasheet, and arrays worked out by hand.
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest

from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs import randomization, servo_ctrl
from dogzilla_gait.errors import ArtifactError, ConfigError
from dogzilla_gait.policies import kinematics as kin

MEASURED_MASS_KG = 0.875  # weighed S1 (dogzilla-s1.md)
STALL_TORQUE_NM = 0.44  # servo datasheet, 4.5 kg·cm


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return model_lib.load_model()


@pytest.fixture(scope="module")
def ids(model: mujoco.MjModel) -> consts.ModelIds:
    return consts.lookup_ids(model)


def _base_frame(data: mujoco.MjData, ids: consts.ModelIds, points: np.ndarray) -> np.ndarray:
    """World points (n, 3) expressed in the base body's frame."""
    rot = data.xmat[ids.root_body].reshape(3, 3)
    return (points - data.xpos[ids.root_body]) @ rot


def _no_warnings(data: mujoco.MjData) -> bool:
    return all(data.warning[i].number == 0 for i in range(int(mujoco.mjtWarning.mjNWARNING)))


# ---------------------------------------------------------------------------------------
# Structure
# ---------------------------------------------------------------------------------------
def test_names_and_ctrl_layout(model: mujoco.MjModel, ids: consts.ModelIds) -> None:
    assert model.nu == consts.NUM_ACTUATORS == 12
    assert model.nq == 7 + 12 and model.nv == 6 + 12
    # Hinges follow the free joint in actuator order, so qpos[7:] lines up with ctrl.
    np.testing.assert_array_equal(ids.qpos_adr, np.arange(7, 19))
    np.testing.assert_array_equal(ids.dof_adr, np.arange(6, 18))
    np.testing.assert_array_equal(ids.actuators, np.arange(12))
    for leg in kin.LEGS:
        for j, kind in enumerate(kin.JOINT_NAMES):
            i = 3 * leg.index + j
            assert consts.actuator_index(leg.name, kind) == i
            assert model.actuator(i).name == f"{leg.name}_{kind}"
            assert model.joint(int(model.actuator_trnid[i, 0])).name == f"{leg.name}_{kind}_joint"
    for name in consts.FOOT_SITES:
        assert "foot" in name
    assert model.site(consts.IMU_SITE).id == ids.imu_site


def test_joint_ranges_are_the_kinematics_limits(model: mujoco.MjModel, ids: consts.ModelIds):
    expected = np.tile(kin.JOINT_LIMITS_RAD, (4, 1))
    np.testing.assert_allclose(model.jnt_range[ids.joints], expected, atol=1e-11)
    np.testing.assert_allclose(model.actuator_ctrlrange[ids.actuators], expected, atol=1e-11)
    assert np.all(model.jnt_limited[ids.joints])


def test_total_mass_is_the_measured_one(model: mujoco.MjModel, ids: consts.ModelIds) -> None:
    assert abs(model.body_mass.sum() - MEASURED_MASS_KG) <= 0.005
    # Right hips carry the left hip's mass (the URDF's right-hip mass is a known error).
    masses = model.body_mass[ids.leg_bodies].reshape(4, 3)
    np.testing.assert_allclose(masses, np.tile(masses[0], (4, 1)), rtol=1e-9)
    np.testing.assert_allclose(masses[0, 0], 0.0196, atol=1e-4)


def test_actuators_are_torque_limited_servos(model: mujoco.MjModel) -> None:
    assert np.all(model.actuator_forcelimited)
    lo, hi = model.actuator_forcerange.T
    assert np.all(hi <= 0.45) and np.all(lo >= -0.45)
    np.testing.assert_allclose(hi, STALL_TORQUE_NM)
    np.testing.assert_allclose(lo, -STALL_TORQUE_NM)


def test_only_feet_and_body_touch_the_floor(model: mujoco.MjModel, ids: consts.ModelIds) -> None:
    floor = ids.floor_geom
    touching = [
        g
        for g in range(model.ngeom)
        if g != floor
        and (
            model.geom_contype[g] & model.geom_conaffinity[floor]
            or model.geom_contype[floor] & model.geom_conaffinity[g]
        )
    ]
    assert sorted(touching) == sorted([*ids.foot_geoms.tolist(), ids.base_geom])
    # No robot geom collides with another robot geom.
    for a in touching:
        for b in touching:
            assert not (model.geom_contype[a] & model.geom_conaffinity[b])


# ---------------------------------------------------------------------------------------
# Kinematics agree with policies.kinematics
# ---------------------------------------------------------------------------------------
def test_foot_sites_equal_forward_kinematics(model: mujoco.MjModel, ids: consts.ModelIds):
    rng = np.random.default_rng(0)
    data = mujoco.MjData(model)
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    for _ in range(200):
        q = rng.uniform(lo, hi, size=(4, 3))
        data.qpos[:3] = rng.uniform(-1.0, 1.0, size=3)
        quat = rng.normal(size=4)
        data.qpos[3:7] = quat / np.linalg.norm(quat)
        data.qpos[ids.qpos_adr] = q.reshape(12)
        mujoco.mj_kinematics(model, data)
        feet = _base_frame(data, ids, data.site_xpos[ids.foot_sites])
        np.testing.assert_allclose(feet, kin.foot_positions(q), atol=1e-6)
        for leg in kin.LEGS:
            np.testing.assert_allclose(
                feet[leg.index], kin.foot_position(q[leg.index], leg), atol=1e-6
            )


def test_home_keyframe_stands_on_the_default_stance(model: mujoco.MjModel, ids: consts.ModelIds):
    data = mujoco.MjData(model)
    model_lib.reset_to_home(model, data)
    feet = _base_frame(data, ids, data.site_xpos[ids.foot_sites])
    stance_mm = np.tile([0.0, 0.0, kin.DEFAULT_STANCE_Z_MM], (4, 1))  # leg frame, z down
    np.testing.assert_allclose(feet, kin.leg_frame_to_body(stance_mm), atol=1e-9)
    np.testing.assert_allclose(data.ctrl, data.qpos[ids.qpos_adr], atol=0)
    np.testing.assert_allclose(model_lib.home_ctrl(model), data.ctrl)
    assert np.all(kin.within_joint_limits(data.qpos[ids.qpos_adr].reshape(4, 3)))
    # The feet just touch the floor: sphere bottoms at z = 0.
    radius = model.geom_size[ids.foot_geoms, 0]
    np.testing.assert_allclose(data.geom_xpos[ids.foot_geoms, 2] - radius, 0.0, atol=1e-9)
    np.testing.assert_allclose(data.qpos[3:7], [1, 0, 0, 0])


# ---------------------------------------------------------------------------------------
# Simulation
# ---------------------------------------------------------------------------------------
def test_random_commands_for_two_seconds_stay_finite(model: mujoco.MjModel) -> None:
    rng = np.random.default_rng(1)
    data = mujoco.MjData(model)
    model_lib.reset_to_home(model, data)
    lo, hi = model.actuator_ctrlrange.T
    for step in range(int(2.0 / model.opt.timestep)):
        if step % 25 == 0:  # a new random pose every 50 ms
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert _no_warnings(data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert model_lib.check_simulation(data) is None


def test_stands_still_at_home_for_five_seconds(model: mujoco.MjModel, ids: consts.ModelIds):
    data = mujoco.MjData(model)
    model_lib.reset_to_home(model, data)
    z0 = data.qpos[2]
    feet0 = data.site_xpos[ids.foot_sites, :2].copy()
    heights = []
    for _ in range(int(5.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        heights.append(data.qpos[2])
    assert np.max(np.abs(np.array(heights) - z0)) < 0.002
    slip = np.linalg.norm(data.site_xpos[ids.foot_sites, :2] - feet0, axis=1)
    assert np.all(slip < 0.001), slip
    assert _no_warnings(data)
    np.testing.assert_array_equal(data.sensordata[ids.foot_contact_adr], 1.0)
    # At rest the accelerometer reads gravity's reaction in the (level) imu frame.
    np.testing.assert_allclose(
        ids.sensor(data, consts.ACCELEROMETER_SENSOR), [0, 0, 9.81], atol=0.05
    )


@pytest.mark.parametrize(
    ("joint", "start_deg"),
    [("FL_shoulder", -30.0), ("FL_thigh", -44.4), ("FL_calf", 78.5), ("RR_thigh", -44.4)],
)
def test_servo_step_response(joint: str, start_deg: float) -> None:
    """A 60° step with the base fixed: 90% in 0.08-0.2 s, torque saturated on the way.

    The servo datasheet gives 0.1 s/60° unloaded, so 90% of a 60° step cannot come much
    before 0.09 s, and a stall-torque-limited servo must be saturated while it moves.
    """
    fixed = model_lib.load_fixed_base_model()
    data = mujoco.MjData(fixed)
    mujoco.mj_resetDataKeyframe(fixed, data, model_lib.home_key_id(fixed))
    act = fixed.actuator(joint).id
    qadr = fixed.jnt_qposadr[fixed.actuator_trnid[act, 0]]
    start, target = math.radians(start_deg), math.radians(start_deg + 60.0)
    data.qpos[qadr] = data.ctrl[act] = start
    for _ in range(250):  # settle the hanging leg
        mujoco.mj_step(fixed, data)
    q0 = data.qpos[qadr]
    data.ctrl[act] = target
    dt = fixed.opt.timestep
    q, force = [], []
    for _ in range(int(0.4 / dt)):
        mujoco.mj_step(fixed, data)
        q.append(data.qpos[qadr])
        force.append(data.actuator_force[act])
    progress = (np.array(q) - q0) / (target - q0)
    i90 = int(np.argmax(progress >= 0.9))
    assert progress[i90] >= 0.9
    t90 = (i90 + 1) * dt
    assert 0.08 <= t90 <= 0.2, t90
    during = np.abs(np.array(force[:i90]))
    assert np.max(during) >= STALL_TORQUE_NM - 1e-9
    assert np.mean(during >= STALL_TORQUE_NM - 1e-9) > 0.5  # saturated most of the move
    assert np.max(np.abs(force)) <= STALL_TORQUE_NM + 1e-12
    assert abs(progress[-1] - 1.0) < 0.05


def test_sensors_read_the_physical_quantities(model: mujoco.MjModel, ids: consts.ModelIds):
    rng = np.random.default_rng(2)
    data = mujoco.MjData(model)
    model_lib.reset_to_home(model, data)
    lo, hi = model.actuator_ctrlrange.T
    data.ctrl[:] = rng.uniform(lo, hi)
    for _ in range(100):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.sensordata[ids.joint_pos_adr], data.qpos[ids.qpos_adr])
    np.testing.assert_allclose(data.sensordata[ids.joint_vel_adr], data.qvel[ids.dof_adr])
    # The free joint's linear velocity is the base origin's world velocity; imu sits there.
    np.testing.assert_allclose(
        ids.sensor(data, consts.BASE_LINVEL_SENSOR), data.qvel[:3], atol=1e-9
    )
    np.testing.assert_allclose(ids.sensor(data, consts.GYRO_SENSOR), data.qvel[3:6], atol=1e-9)
    quat = ids.sensor(data, consts.IMU_QUAT_SENSOR)
    assert np.allclose(quat, data.qpos[3:7], atol=1e-9) or np.allclose(quat, -data.qpos[3:7])


def test_foot_contacts_off_when_hanging() -> None:
    fixed = model_lib.load_fixed_base_model()
    data = mujoco.MjData(fixed)
    mujoco.mj_resetDataKeyframe(fixed, data, model_lib.home_key_id(fixed))
    mujoco.mj_forward(fixed, data)
    fixed_ids = consts.lookup_ids(fixed)
    np.testing.assert_array_equal(data.sensordata[fixed_ids.foot_contact_adr], 0.0)
    assert fixed.nq == 12
    np.testing.assert_allclose(data.xpos[fixed_ids.root_body], [0, 0, 0.3])


def test_check_simulation_names_the_problem(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    model_lib.reset_to_home(model, data)
    assert model_lib.check_simulation(data) is None
    data.qvel[7] = np.nan
    assert "qvel" in model_lib.check_simulation(data)
    model_lib.reset_to_home(model, data)
    data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number = 1
    assert "mjWARN_BADQACC" in model_lib.check_simulation(data)


def test_missing_model_file_is_a_project_error(tmp_path) -> None:
    with pytest.raises(ArtifactError):
        model_lib.load_model(tmp_path / "nope.xml")


# ---------------------------------------------------------------------------------------
# Command pipeline
# ---------------------------------------------------------------------------------------
def test_delay_ctrl_shifts_rows_and_fills_with_initial() -> None:
    ctrl = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])
    initial = np.array([0.0, -1.0])
    np.testing.assert_array_equal(
        servo_ctrl.delay_ctrl(ctrl, 2, initial), [[0, -1], [0, -1], [1, 10], [2, 20]]
    )
    np.testing.assert_array_equal(
        servo_ctrl.delay_ctrl(ctrl, np.array([0, 1]), initial), [[1, -1], [2, 10], [3, 20], [4, 30]]
    )
    np.testing.assert_array_equal(servo_ctrl.delay_ctrl(ctrl, 0, initial), ctrl)
    np.testing.assert_array_equal(servo_ctrl.delay_ctrl(ctrl, 9, initial), np.tile(initial, (4, 1)))
    with pytest.raises(ValueError):
        servo_ctrl.delay_ctrl(ctrl, -1, initial)


def test_rate_limit_ctrl_matches_hand_computed_ramps() -> None:
    # dt 0.1 s at 3 rad/s: at most 0.3 rad per row. Column 0 jumps twice; column 1 is slow.
    a = [0.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, -0.5, -0.5, -0.5]
    b = [0.0, 0.1, 0.2, 0.3, 0.3, 0.3, 0.2, 0.1, 0.0, 0.0]
    out = servo_ctrl.rate_limit_ctrl(np.column_stack([a, b]), 0.1, 3.0, np.zeros(2))
    np.testing.assert_allclose(out[:, 0], [0, 0.3, 0.6, 0.9, 0.6, 0.5, 0.5, 0.2, -0.1, -0.4])
    np.testing.assert_allclose(out[:, 1], b, atol=0)
    # A start away from the first command ramps from the start; per-actuator limits.
    out = servo_ctrl.rate_limit_ctrl(np.array([[0.0, 0.0]] * 3), 0.5, np.array([1.0, 4.0]), [1, 1])
    np.testing.assert_allclose(out, [[0.5, 0.0], [0.0, 0.0], [0.0, 0.0]])
    same = np.column_stack([a, b])
    np.testing.assert_array_equal(servo_ctrl.rate_limit_ctrl(same, 0.1, math.inf, [0, 0]), same)


def test_rate_limit_ctrl_equals_a_plain_loop_on_random_commands() -> None:
    rng = np.random.default_rng(3)
    ctrl = np.cumsum(rng.normal(scale=0.01, size=(400, 12)), axis=0)
    ctrl[rng.integers(0, 400, size=15)] += rng.normal(scale=0.5, size=(15, 12))  # jumps
    initial = rng.normal(scale=0.2, size=12)
    limit = 0.02
    expected = np.empty_like(ctrl)
    prev = initial.copy()
    for t in range(len(ctrl)):
        for j in range(12):
            prev[j] += min(max(ctrl[t, j] - prev[j], -limit), limit)
        expected[t] = prev
    out = servo_ctrl.rate_limit_ctrl(ctrl, 0.002, limit / 0.002, initial)
    np.testing.assert_allclose(out, expected, atol=1e-12)
    steps = np.abs(np.diff(out, axis=0, prepend=initial[None]))
    assert np.all(steps <= limit + 1e-12)


# ---------------------------------------------------------------------------------------
# Randomisation and options
# ---------------------------------------------------------------------------------------
def test_randomize_is_reproducible_and_stays_in_range(model: mujoco.MjModel, ids: consts.ModelIds):
    options = randomization.SimOptions(randomize=True, seed=7)
    first, second, other = copy.copy(model), copy.copy(model), copy.copy(model)
    drawn = randomization.randomize_model(first, options.make_rng(), options, nominal=model)
    again = randomization.randomize_model(second, options.make_rng(), options, nominal=model)
    for key in drawn:
        np.testing.assert_array_equal(drawn[key], again[key])
    for field in (
        "geom_friction",
        "body_mass",
        "body_inertia",
        "actuator_gainprm",
        "actuator_biasprm",
    ):
        np.testing.assert_array_equal(getattr(first, field), getattr(second, field))
    different = randomization.randomize_model(
        other, np.random.default_rng(8), options, nominal=model
    )
    assert not np.array_equal(drawn["kp"], different["kp"])

    lo, hi = options.foot_friction_range
    assert np.all((drawn["foot_friction"] >= lo) & (drawn["foot_friction"] <= hi))
    np.testing.assert_array_equal(first.geom_friction[ids.foot_geoms, 0], drawn["foot_friction"])
    scale = first.body_mass[1:] / model.body_mass[1:]
    assert np.all((scale >= 0.9 - 1e-12) & (scale <= 1.1 + 1e-12))
    kp_nominal = model.actuator_gainprm[:, 0]
    assert np.all(np.abs(first.actuator_gainprm[:, 0] / kp_nominal - 1.0) <= 0.2 + 1e-12)
    np.testing.assert_array_equal(first.actuator_biasprm[:, 1], -first.actuator_gainprm[:, 0])
    assert 0.020 <= drawn["latency_s"] <= 0.080
    assert drawn["latency_steps"] == round(drawn["latency_s"] / model.opt.timestep)
    # Re-randomising from the nominal model does not compound the factors.
    randomization.randomize_model(first, np.random.default_rng(9), options, nominal=model)
    assert np.all(np.abs(first.actuator_gainprm[:, 0] / kp_nominal - 1.0) <= 0.2 + 1e-12)


def test_randomized_foot_friction_is_what_the_contacts_use(model: mujoco.MjModel):
    options = randomization.SimOptions(randomize=True, foot_friction_range=(0.5, 0.7), seed=1)
    randomized = copy.copy(model)
    drawn = randomization.randomize_model(randomized, options.make_rng(), options)
    data = mujoco.MjData(randomized)
    model_lib.reset_to_home(randomized, data)
    for _ in range(20):
        mujoco.mj_step(randomized, data)
    rids = consts.lookup_ids(randomized)
    seen = {}
    for c in data.contact[: data.ncon]:
        foot = set(rids.foot_geoms.tolist()) & {c.geom1, c.geom2}
        if foot:
            seen[foot.pop()] = c.friction[0]
    assert len(seen) == 4
    for leg, geom in enumerate(rids.foot_geoms):
        assert seen[geom] == pytest.approx(drawn["foot_friction"][leg])


def test_sim_options_validate_and_convert() -> None:
    options = randomization.SimOptions(latency_range_s=[0.01, 0.05])  # as a YAML list
    assert options.latency_range_s == (0.01, 0.05)
    assert randomization.SimOptions().latency_steps(0.002) == 20
    assert "seed" in randomization.SimOptions.field_names()
    with pytest.raises(ConfigError, match="kp_scale_range"):
        randomization.SimOptions(kp_scale_range=(1.2, 0.8))
    with pytest.raises(ConfigError):
        randomization.SimOptions(servo_speed_limit_rad_s=0.0)
    with pytest.raises(ConfigError):
        randomization.SimOptions(foot_friction_range=(0.0, 1.0))
