"""One env step against MuJoCo stepped by hand and the gait written out sample by sample.

The env runs a cycle in MuJoCo's C rollout, takes its joint targets from a cache, and
measures from sensors. Here the same cycle is replayed with a bare ``mj_step`` loop and
measured from MuJoCo's own state (``qpos``, ``xmat``, ``actuator_force``), and the joint
targets are checked by forward kinematics against the step function at the held times.
None of the env's measurement code is used.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dogzilla_gait.envs import constants
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.policies.gait import leg_frame_targets
from dogzilla_gait.policies.kinematics import foot_positions, leg_frame_to_body

# Actions that change, repeat (the cached targets) and come back.
ACTIONS = ([0.0, 0.0, 0.0, 0.0], [0.4, -0.3, 0.2, 0.5], [0.0, 0.0, 0.0, 0.0],
           [0.4, -0.3, 0.2, 0.5], [0.4, -0.3, 0.2, 0.5])  # fmt: skip


def _replay(model, state0, warmstart, ctrl):
    """Step ``ctrl`` by hand; per step what MuJoCo computed from the state before it."""
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    data.qacc_warmstart[:] = warmstart
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, constants.ROOT_BODY)
    dofs = model.jnt_dofadr[model.actuator_trnid[:, 0]]
    up_z, power, height, states = [], [], [], []
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    for row in ctrl:
        joint_vel = data.qvel[dofs].copy()
        data.ctrl[:] = row
        mujoco.mj_step(model, data)
        # xmat and actuator_force are those of the state the step started from
        up_z.append(data.xmat[base][8])
        power.append(np.abs(data.actuator_force * joint_vel).sum())
        height.append(data.qpos[2])
        mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        states.append(state.copy())
    return np.array(up_z), np.array(power), np.array(height), np.array(states)


@pytest.mark.parametrize("kwargs", [{}, {"latency_s": 0.04, "servo_speed_limit_radps": 6.0}])
def test_each_step_matches_mujoco_stepped_by_hand(kwargs):
    env = DogzillaGaitEnv(max_cycles=len(ACTIONS), **kwargs)
    env.reset(seed=0)
    nq = env.model.nq
    for action in ACTIONS:
        state0 = env.sim.get_state(env.model, env.data)
        warmstart = env.data.qacc_warmstart.copy()
        obs, reward, terminated, _, info = env.step(np.array(action, dtype=np.float32))
        rollout = env.last_rollout
        ctrl, states = rollout["ctrl"], rollout["state"]
        up_z, power, height, replayed = _replay(env.model, state0, warmstart, ctrl)
        # the C rollout is mj_step: the same states, to the last bit
        np.testing.assert_array_equal(states, replayed)
        np.testing.assert_array_equal(env.sim.get_state(env.model, env.data), replayed[-1])

        qpos0, qpos1 = state0[1 : 1 + nq], replayed[-1, 1 : 1 + nq]
        w, x, y, z = qpos0[3:7]
        yaw0 = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        forward = (qpos1[:2] - qpos0[:2]) @ [math.cos(yaw0), math.sin(yaw0)]
        duration = len(ctrl) * env.dt
        assert info["duration_s"] == pytest.approx(duration, rel=1e-12)
        assert info["distance_m"] == pytest.approx(forward, abs=1e-12)
        assert info["speed_mps"] == pytest.approx(forward / duration, abs=1e-12)
        tilt = math.degrees(math.acos(min(1.0, float(up_z.min()))))
        assert info["tilt_max_deg"] == pytest.approx(tilt, abs=1e-9)
        assert info["energy_j"] == pytest.approx(power.sum() * env.dt, rel=1e-9)
        assert not terminated and height.min() > env.min_base_height_m
        speed_error = np.clip(env.target_speed - forward / duration, -0.5, 0.5)
        assert info["reward_velocity"] == pytest.approx(
            -env.velocity_weight * speed_error**2, rel=1e-12
        )
        assert info["reward_stability"] == pytest.approx(
            -env.stability_weight * (env.stability_ref_m - info["margin_mean_clipped_m"]) ** 2,
            rel=1e-12,
        )
        assert reward == pytest.approx(sum(info[f"reward_{k}"] for k in ("velocity",
                                       "stability", "realism", "fall", "termination")))  # fmt: skip
        assert env.observation_space.contains(obs)
    env.close()


def test_joint_targets_are_the_step_function_held_between_control_instants():
    env = DogzillaGaitEnv(max_cycles=4)
    env.reset(seed=0)
    action = np.array([0.4, -0.3, 0.2, 0.5], dtype=np.float32)
    params = env.action_to_params(action)
    env.step(action)
    first = env.last_rollout["ctrl"]
    env.step(np.zeros(4, dtype=np.float32))
    env.step(action)
    again = env.last_rollout["ctrl"]
    np.testing.assert_array_equal(first, again)  # a repeated action: the same targets
    with pytest.raises(ValueError):
        again[0, 0] = 0.0  # shared between cycles, so nobody may write into it

    n = len(first)
    assert n == round(params.period_s / env.dt)
    for k in range(0, n, 7):  # physics steps inside and at the edges of the holds
        held_s = math.floor(k * env.dt / env.control_period_s + 1e-9) * env.control_period_s
        feet_mm, contacts = leg_frame_targets(params, np.array([held_s]))
        target_m = leg_frame_to_body(feet_mm[0])
        reached_m = foot_positions(first[k].reshape(4, 3))  # forward kinematics
        np.testing.assert_allclose(reached_m, target_m, atol=1e-9)
    env.close()
