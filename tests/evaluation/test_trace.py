"""Trace math: base pose, measured feet, trailing means, the planned targets."""

from __future__ import annotations

import mujoco
import numpy as np

from dogzilla_gait.evaluation.trace import (
    feet_in_leg_frame,
    planned_leg_targets,
    quat_to_matrix,
    trailing_mean,
)
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.kinematics import body_to_leg_frame, foot_positions
from tests.evaluation.conftest import PERIOD_S


def test_quat_to_matrix_matches_mujoco():
    rng = np.random.default_rng(0)
    quats = rng.normal(size=(20, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    ours = quat_to_matrix(quats)
    for q, r in zip(quats, ours):
        ref = np.zeros(9)
        mujoco.mju_quat2Mat(ref, q)
        np.testing.assert_allclose(r, ref.reshape(3, 3), atol=1e-12)


def test_measured_feet_equal_forward_kinematics_on_a_tilted_base():
    """Sensors + base pose give the FK of the joint angles, whatever the base pose."""
    from dogzilla_gait.envs import constants
    from dogzilla_gait.envs.model import load_model

    model = load_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    q = rng.uniform(-0.3, 0.3, size=12)
    data.qpos[:3] = [0.3, -0.2, 0.4]
    quat = rng.normal(size=4)
    data.qpos[3:7] = quat / np.linalg.norm(quat)
    data.qpos[7:] = q
    mujoco.mj_forward(model, data)
    sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in constants.FOOT_SITES]
    measured = feet_in_leg_frame(
        data.site_xpos[sites][None], data.qpos[None, :3], data.qpos[None, 3:7]
    )[0]
    expected = body_to_leg_frame(foot_positions(q.reshape(4, 3)))
    np.testing.assert_allclose(measured, expected, atol=1e-6)


def test_trailing_mean_against_a_loop():
    rng = np.random.default_rng(2)
    v = rng.normal(size=50)
    w = rng.integers(1, 12, size=50)
    naive = [v[max(0, i - w[i] + 1) : i + 1].mean() for i in range(50)]
    np.testing.assert_allclose(trailing_mean(v, w), naive)


def test_planned_targets_are_held_for_the_control_period():
    params = GaitParams(period_s=PERIOD_S)
    feet, support = planned_leg_targets(params, n_steps=200, dt_s=0.002, control_period_s=0.02)
    assert feet.shape == (200, 4, 3) and support.shape == (200, 4)
    blocks = feet.reshape(20, 10, 4, 3)  # 10 physics steps per 20 ms target
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 10, axis=1))
    # Duty factor 0.75: each foot is planned on the ground for 3/4 of the cycle.
    np.testing.assert_allclose(support.mean(axis=0), 0.75, atol=0.06)
