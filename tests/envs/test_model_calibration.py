"""The MuJoCo model built for a calibration, and lifted onto a stand."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.policies import kinematics as kin
from dogzilla_gait.policies.calibration_data import (
    DEFAULT_CALIBRATION,
    Calibration,
    Kinematics,
    ServoZero,
)

TRUTH = Calibration(
    Kinematics(
        l1_mm=33.0,
        l2_mm=58.0,
        l3_mm=80.0,
        shoulder=ServoZero(-2.0, 1),
        thigh=ServoZero(6.0, -1),
        calf=ServoZero(95.0, -1),
    )
)


def _sites(model, data, q):
    ids = consts.lookup_ids(model)
    data.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
    data.qpos[ids.qpos_adr] = q.reshape(-1)
    mujoco.mj_forward(model, data)
    return np.array([data.site(name).xpos for name in consts.FOOT_SITES])


# The hand-written model, compiled by MuJoCo's own loader (no spec editing involved).
SCENE_XML = Path(model_lib.__file__).parent / "assets" / "dogzilla" / "scene.xml"
# Every compiled field apply_calibration writes: body and site positions, the capsules'
# fromto (pos, quat, size) and the spheres' pos, joint ranges and the actuators' inherited
# ones, the home keyframe.
CALIBRATED_FIELDS = (
    "body_pos",
    "site_pos",
    "geom_pos",
    "geom_quat",
    "geom_size",
    "jnt_range",
    "actuator_ctrlrange",
    "key_qpos",
    "key_ctrl",
)


def test_default_calibration_gives_the_model_the_xml_has():
    xml = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    loaded = model_lib.load_model(calibration=DEFAULT_CALIBRATION)
    for field in CALIBRATED_FIELDS:
        np.testing.assert_array_equal(getattr(loaded, field), getattr(xml, field), err_msg=field)
    # Rebuilt by apply_calibration from the default numbers, over a model first rebuilt for
    # another robot (so every field it sets must be set back), it is the XML again: the
    # hand-written numbers are the defaults' geometry, servo zero and stance.
    spec = model_lib.load_spec()
    model_lib.apply_calibration(spec, TRUTH)
    model_lib.apply_calibration(spec, DEFAULT_CALIBRATION)
    rebuilt = spec.compile()
    for field in CALIBRATED_FIELDS:
        np.testing.assert_allclose(
            getattr(rebuilt, field), getattr(xml, field), rtol=0, atol=1e-9, err_msg=field
        )


def test_calibrated_model_feet_are_the_forward_kinematics_of_that_geometry():
    model = model_lib.load_model(calibration=TRUTH)
    data = mujoco.MjData(model)
    limits = TRUTH.kinematics.joint_limits_rad
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(limits[:, 0], limits[:, 1], size=(4, 3))
        np.testing.assert_allclose(
            _sites(model, data, q), kin.foot_positions(q, TRUTH.geometry), atol=1e-9
        )
    # Calf straight along the thigh: the foot L2 + L3 = 138 mm below the thigh joint, which
    # sits L1 = 33 mm outboard (MuJoCo's own site, no kinematics code involved).
    model_lib.reset_to_home(model, data)
    straight = _sites(model, data, np.zeros((4, 3)))
    np.testing.assert_allclose(straight[0], [0.075, 0.0225 + 0.033, -0.138], atol=1e-12)


def test_calibrated_model_ranges_and_home_follow_the_servo_zero():
    model = model_lib.load_model(calibration=TRUTH)
    ids = consts.lookup_ids(model)
    # MOTOR_LIMIT through q = offset + sign * s: thigh 6 - [-66, 93] = [-87, 72] deg,
    # calf 95 - [-73, 57] = [38, 168] deg, shoulder -2 + [-31, 31] = [-33, 29] deg.
    expected = np.deg2rad([[-33.0, 29.0], [-87.0, 72.0], [38.0, 168.0]])
    np.testing.assert_allclose(
        model.jnt_range[ids.joints].reshape(4, 3, 2)[0], expected, atol=1e-12
    )
    np.testing.assert_allclose(model.actuator_ctrlrange[ids.actuators][:3], expected, atol=1e-12)
    data = mujoco.MjData(model)
    model_lib.reset_to_home(model, data)
    feet = np.array([data.site(n).xpos for n in consts.FOOT_SITES]) - data.qpos[:3]
    # The home stance: every foot 105 mm below its thigh joint.
    np.testing.assert_allclose(
        kin.body_to_leg_frame(feet, None, TRUTH.geometry), np.tile([0, 0, 105.0], (4, 1)), atol=1e-6
    )


@pytest.mark.parametrize("calibration", [None, TRUTH])
def test_lifted_model_holds_the_base_in_the_air_with_the_legs_free(calibration):
    model = model_lib.load_model(calibration=calibration, lifted=True)
    data = mujoco.MjData(model)
    model_lib.reset_to_home(model, data)
    ids = consts.lookup_ids(model)
    data.ctrl[ids.actuators] = model.key_ctrl[0] + 0.3  # swing every joint
    for _ in range(1000):  # 2 s
        mujoco.mj_step(model, data)
    assert data.qpos[2] == pytest.approx(model_lib.LIFT_HEIGHT_M, abs=0.003)
    feet_z = np.array([data.site(n).xpos[2] for n in consts.FOOT_SITES])
    assert np.all(feet_z > 0.1)  # far above the floor
    np.testing.assert_allclose(data.qpos[ids.qpos_adr], data.ctrl[ids.actuators], atol=0.02)
    assert model_lib.check_simulation(data) is None
