"""``DogzillaSteer-v0``: the twist it measures, its reward, its refusals, the turning gate.

The measured twist is held against MuJoCo's own base pose (``data.qpos`` and
``mju_quat2Mat``, not the env's pose helpers); the commanded path against a numerical
integration of the held command; the reward's stability term against the thesis' eq. 34
written out here.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from dogzilla_gait.envs import STEER_ENV_ID, realism, register_envs
from dogzilla_gait.envs.gait_rollout import CycleMetrics, SteeredCycle, cycle_joint_targets
from dogzilla_gait.envs.steer_cycle import body_twist, commanded_pose
from dogzilla_gait.envs.steer_env import STEER_REWARD_TERMS, DogzillaSteerEnv, SteerCycleMetrics
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.gait import GaitParams, LegStrokes
from dogzilla_gait.policies.steer import Twist


@pytest.fixture(scope="module")
def env():
    e = DogzillaSteerEnv(command=(0.10, 0.05, 0.5), max_cycles=4)
    yield e
    e.close()


def _pose(data: mujoco.MjData):
    """Base x, y (m) and heading (rad) from qpos, the heading off the rotation matrix."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, data.qpos[3:7])
    return float(data.qpos[0]), float(data.qpos[1]), math.atan2(rot[3], rot[0])


def test_measured_twist_is_mujocos_own_base_pose_change(env):
    env.reset(seed=0)
    for _ in range(2):
        x0, y0, yaw0 = _pose(env.data)
        t0 = float(env.data.time)
        _, reward, terminated, _, info = env.step_row({"period_s": 0.4, "beta": 0.55})
        x1, y1, yaw1 = _pose(env.data)
        duration = float(env.data.time) - t0
        assert not terminated and duration == pytest.approx(info["duration_s"], abs=1e-12)
        # displacement in the heading at the cycle's start; yaw change over the cycle
        dx, dy = x1 - x0, y1 - y0
        vx = (dx * math.cos(yaw0) + dy * math.sin(yaw0)) / duration
        vy = (-dx * math.sin(yaw0) + dy * math.cos(yaw0)) / duration
        wz = (yaw1 - yaw0) / duration
        assert info["vx_mps"] == pytest.approx(vx, abs=1e-9)
        assert info["vy_mps"] == pytest.approx(vy, abs=1e-9)
        assert info["wz_radps"] == pytest.approx(wz, abs=1e-9)
        assert info["wz_error_radps"] == pytest.approx(0.5 - wz, abs=1e-9)
        assert reward == pytest.approx(sum(info[f"reward_{t}"] for t in STEER_REWARD_TERMS))
    # the robot really turns left under wz = 0.5 rad/s (not a measurement of nothing)
    assert info["wz_radps"] > 0.2


def test_zero_tracking_error_leaves_the_stability_term_alone(env):
    env.reset(seed=0)
    margin = 0.03
    fields = {f.name: 0.0 for f in dataclasses.fields(CycleMetrics)}
    fields.update(margin_mean_clipped_m=margin, gyro_rms_radps=(0.0, 0.0, 0.0), duration_s=0.4)
    cycle = CycleMetrics(**fields)
    assert cycle.margin_mean_clipped_m == margin
    steer = SteerCycleMetrics(cycle, env.command)  # walked exactly what was commanded
    terms = env.steer_terms(steer, {}, ended=False)
    # thesis eq. 34: w_s (S_ref - S)^2 with S_ref 0.01 m, w_s 1000 / m^2
    assert sum(terms.values()) == pytest.approx(-1000.0 * (0.01 - margin) ** 2, abs=1e-12)
    assert terms["tracking"] == 0.0


def test_a_row_deploy_would_refuse_is_not_run_and_costs_the_worst_cycle(env):
    env.reset(seed=0, options={"command": [0.3, 0.0, 0.0]})
    t0 = float(env.data.time)
    _, reward, terminated, _, info = env.step_row({"period_s": 1.2, "beta": 0.9})
    assert "leg limit" in info["invalid_reason"] and not terminated
    assert float(env.data.time) == t0  # no physics ran
    # W = w_t * 3 axes * clip^2 + w_s * (largest margin error)^2 = 20*3*4 + 1000*0.09^2
    assert reward == pytest.approx(-(240.0 + 8.1), abs=1e-9)


def test_the_command_is_drawn_from_the_box_and_observed():
    e = DogzillaSteerEnv(max_cycles=2)
    try:
        seen = []
        for seed in range(6):
            obs, info = e.reset(seed=seed)
            vx, vy, wz = info["command"]
            assert -0.15 <= vx <= 0.30 and -0.10 <= vy <= 0.10 and -1.5 <= wz <= 1.5
            assert obs[:3] == pytest.approx([vx / 0.2, vy / 0.1, wz / 1.0], abs=1e-6)
            seen.append(info["command"])
        assert len({tuple(c) for c in seen}) == 6
    finally:
        e.close()


def test_bad_command_boxes_and_commands_are_one_line_config_errors():
    with pytest.raises(ConfigError, match="vx_mps range .* not inside"):
        DogzillaSteerEnv(command_vx_range_mps=(-0.15, 0.9))
    with pytest.raises(ConfigError, match="wz"):
        DogzillaSteerEnv(command=(0.0, 0.0, 2.0))


def test_the_env_passes_gymnasiums_checker():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    register_envs()
    e = gymnasium.make(STEER_ENV_ID, max_cycles=2)
    try:
        check_env(e.unwrapped, skip_render_check=True)
    finally:
        e.close()


def test_a_steered_cycle_with_the_gaits_own_strokes_is_the_straight_cycle():
    params = GaitParams(xs_mm=-12.0, xg_mm=18.0, beta=0.6, period_s=0.4, phase_order="trot")
    own = LegStrokes(*(np.full(4, v) for v in (-12.0, 18.0, 0.0, 0.0)))
    straight = cycle_joint_targets(params, 200, 0.002, 0.02)
    steered = cycle_joint_targets(SteeredCycle.of(params, own), 200, 0.002, 0.02)
    assert np.array_equal(straight[0], steered[0]) and np.array_equal(straight[1], steered[1])


def test_commanded_path_is_the_held_command_integrated():
    command = Twist(0.2, -0.05, 0.8)
    pose0 = (0.3, -0.1, 0.4)
    x, y, yaw = pose0
    dt = 1e-5
    for _ in range(int(round(1.5 / dt))):  # midpoint rule on the heading
        mid = yaw + 0.5 * dt * command.wz_radps
        x += dt * (command.vx_mps * math.cos(mid) - command.vy_mps * math.sin(mid))
        y += dt * (command.vx_mps * math.sin(mid) + command.vy_mps * math.cos(mid))
        yaw += dt * command.wz_radps
    assert commanded_pose(command, pose0, 1.5) == pytest.approx((x, y, yaw), abs=1e-8)
    straight = commanded_pose(Twist(0.2, 0.1, 0.0), (0.0, 0.0, math.pi / 2), 2.0)
    assert straight == pytest.approx((-0.2, 0.4, math.pi / 2), abs=1e-12)
    # a body twist measured between two poses of that path over a short span is the command
    walked = body_twist(pose0, commanded_pose(command, pose0, 1e-4), 1e-4)
    assert walked.as_array() == pytest.approx(command.as_array(), abs=1e-4)


def test_a_turn_bought_by_sliding_fails_the_turning_gate():
    stepped = {
        realism.SPEED_KEY: 0.10,
        realism.KINEMATIC_KEY: 0.10,
        realism.YAW_KEY: 0.52,
        realism.KINEMATIC_YAW_KEY: 0.50,
        realism.SLIP_KEY: 2.0,
    }
    assert realism.twist_violations(stepped) == ()
    slid = dict(stepped, **{realism.YAW_KEY: 0.9})  # turns 1.8 x what the feet push
    over = realism.twist_excesses(slid)
    assert realism.twist_violations(slid) == ("yaw_excess",)
    assert over["yaw_excess"] == pytest.approx((0.9 - 0.55) / 0.55)
    # a gait whose feet do not turn it: a drift up to 0.1 rad/s passes (tracking's charge,
    # heading hold's work), a faster one is past the gate by its excess over 0.1 rad/s
    straight = dict(stepped, **{realism.YAW_KEY: -0.08, realism.KINEMATIC_YAW_KEY: 0.0})
    assert realism.twist_excesses(straight)["yaw_excess"] == 0.0
    spun = dict(straight, **{realism.YAW_KEY: -0.25})
    assert realism.twist_excesses(spun)["yaw_excess"] == pytest.approx((0.25 - 0.1) / 0.1)
    # the straight gates are unchanged: the speed gate reads the same keys as before
    assert realism.excesses(stepped) == {
        k: v for k, v in realism.twist_excesses(stepped).items() if k != "yaw_excess"
    }


def test_a_refused_rows_excess_grows_with_how_far_past_the_limits_it_is():
    from dogzilla_gait.envs.steer_cycle import SERVO_HEADROOM, row_excess, row_strokes
    from dogzilla_gait.policies.servo_speed import joint_step_limit_rad, max_cycle_joint_step_rad

    params = GaitParams(0.0, 0.0, zn_mm=105.0, zm_mm=10.0, beta=0.6, period_s=0.3,
                        shape="ellipse")  # fmt: skip
    command = Twist(0.0, 0.0, 1.5)
    gains = {"gain_vx": 1.0, "gain_vy": 1.0}
    excesses = []
    for gain in (0.6, 1.0, 1.4, 1.8):
        values = dict(gains, gain_wz=gain)
        strokes, _ = row_strokes(params, command, values, 0.02)
        excess = row_excess(params, command, values, 0.02)
        assert (excess == 0.0) == (strokes is not None)  # zero exactly when deploy sends it
        if strokes is not None:  # inside: the servo share, recomputed, is within the room
            share = max_cycle_joint_step_rad(params, 0.02, strokes=strokes)
            assert share / float(joint_step_limit_rad(0.02)) <= SERVO_HEADROOM
        excesses.append(excess)
    assert excesses[-1] > 0.0 and excesses == sorted(excesses)  # a slope back inside
