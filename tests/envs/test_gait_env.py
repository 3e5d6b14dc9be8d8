"""Contract tests of DogzillaGait-v1 (Gymnasium's and SB3's checkers, seeding, reward sum)."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dogzilla_gait  # noqa: F401  (registers the env)
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.envs.gait_reward import REWARD_TERMS
from dogzilla_gait.envs.gait_spaces import ACTION_RANGES
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.gait import PARAM_RANGES, GaitParams
from dogzilla_gait.policies.gait_file import load_gait_file


@pytest.fixture(scope="module")
def env():
    e = DogzillaGaitEnv(max_cycles=3)
    yield e
    e.close()


def test_registered_with_gymnasium():
    e = gym.make("DogzillaGait-v1", max_cycles=2)
    obs, _ = e.reset(seed=1)
    assert e.observation_space.contains(obs)
    e.close()


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    e = DogzillaGaitEnv(max_cycles=2, period_s=0.4)
    check_env(e, skip_render_check=True)
    e.close()


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    e = DogzillaGaitEnv(max_cycles=2, period_s=0.4)
    check_env(e, warn=True)
    e.close()


def test_action_ranges_inside_vendor_limits():
    for name, (lo, hi) in ACTION_RANGES.items():
        plo, phi, _ = PARAM_RANGES[name]
        assert plo <= lo < hi <= phi, name


def test_action_mapping_endpoints(env):
    low = env.action_to_params(-np.ones(4))
    high = env.action_to_params(np.ones(4))
    assert (low.xs_mm, low.xg_mm, low.zm_mm, low.beta) == (-35.0, -5.0, 5.0, 0.5)
    assert (high.xs_mm, high.xg_mm, high.zm_mm, high.beta) == (5.0, 35.0, 30.0, 0.9)
    mid = env.action_to_params(np.zeros(4))
    assert mid.xs_mm == pytest.approx(-15.0) and mid.beta == pytest.approx(0.7)


def test_same_seed_same_trajectory():
    def run(seed):
        e = DogzillaGaitEnv(max_cycles=3, randomize=True)
        obs, _ = e.reset(seed=seed)
        out = [obs]
        for a in ([0.2, 0.3, 0.0, 0.5], [0.0, 0.5, -0.2, 0.4]):
            obs, r, *_ = e.step(np.array(a, dtype=np.float32))
            out.append(np.append(obs, r))
        e.close()
        return np.concatenate(out)

    first, again, other = run(7), run(7), run(8)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_reward_is_sum_of_named_terms(env):
    env.reset(seed=0)
    for a in ([0.0, 0.0, 0.0, 0.0], [0.5, 0.8, 0.2, -0.5]):
        _, reward, _, _, info = env.step(np.array(a, dtype=np.float32))
        terms = [info[f"reward_{name}"] for name in REWARD_TERMS]
        assert reward == pytest.approx(sum(terms), abs=1e-12)
        # eqs. 32-34 from the measured averages, recomputed here
        dv = info["target_speed_mps"] - info["speed_mps"]
        ds = env.stability_ref_m - info["margin_mean_clipped_m"]
        assert info["reward_velocity"] == pytest.approx(-env.velocity_weight * dv * dv)
        assert info["reward_stability"] == pytest.approx(-env.stability_weight * ds * ds)
        assert info["reward_fall"] == 0.0 and info["reward_termination"] == 0.0
        # the clipped mean the reward uses never lies below the true mean
        assert info["margin_mean_clipped_m"] >= info["margin_mean_m"] - 1e-12


def test_push_over_terminates_with_fall():
    e = DogzillaGaitEnv(max_cycles=5)
    e.reset(seed=0)
    e.data.qvel[3] = 40.0  # a hard roll kick topples the robot
    _, reward, terminated, truncated, info = e.step(np.zeros(4, dtype=np.float32))
    assert terminated and not truncated
    assert info["termination_reason"] == "fall"
    assert info["reward_fall"] == -e.fall_penalty
    terms = [info[f"reward_{name}"] for name in REWARD_TERMS]
    assert reward == pytest.approx(sum(terms), abs=1e-9)
    e.close()


# W, the worst cost of one cycle, from the Rewards section's formula and the defaults:
# w_v·0.5² + w_s·max(S_ref - floor, ceiling - S_ref)² = 400·0.25 + 1000·0.09².
WORST_CYCLE_COST = 400.0 * 0.5**2 + 1000.0 * max(0.01 + 0.05, 0.10 - 0.01) ** 2
POOR_GAIT = GaitParams(xs_mm=-2.0, xg_mm=2.0, zm_mm=10.0, beta=0.8, period_s=0.6)


def _episode_return(env, params, tilt_deg=0.0, blow_up=False):
    env.reset(seed=0, options={"target_speed_mps": 0.15})
    if tilt_deg:
        half = math.radians(tilt_deg) / 2  # roll about the body's x axis
        env.data.qpos[3:7] = [math.cos(half), math.sin(half), 0.0, 0.0]
        env.data.qpos[2] += 0.05  # clear of the floor: tilted, not buried
        env.data.qvel[:] = 0.0
    if blow_up:
        env.data.qvel[:] = 1e12
    mujoco.mj_forward(env.model, env.data)
    total, infos = 0.0, []
    for _ in range(env.max_cycles):
        _, reward, terminated, truncated, info = env.step_params(params)
        total += reward
        infos.append(info)
        if terminated or truncated:
            break
    return total, infos


@pytest.mark.parametrize("how", ["tilted", "blow_up"])
def test_falling_or_blowing_up_returns_less_than_walking_badly(how):
    e = DogzillaGaitEnv(max_cycles=4)
    poor, poor_infos = _episode_return(e, POOR_GAIT)
    assert len(poor_infos) == 4 and not any(i["fell"] for i in poor_infos)  # stays up
    assert poor < -4 * 1.0  # and walks badly: more than 1 per cycle
    if how == "tilted":
        ended, infos = _episode_return(e, POOR_GAIT, tilt_deg=e.fall_tilt_deg + 15.0)
        assert infos[-1]["termination_reason"] == "fall"
    else:
        ended, infos = _episode_return(e, POOR_GAIT, blow_up=True)
        assert infos[-1]["termination_reason"].startswith(("mujoco_warning", "nan_state"))
    assert len(infos) == 1 and math.isfinite(ended)
    assert ended < poor
    # worse than the worst episode of the same length that stays up (every cycle at W)
    assert ended == pytest.approx(-4 * WORST_CYCLE_COST - e.fall_penalty)
    assert ended < -4 * WORST_CYCLE_COST <= poor
    # a blow-up keeps every term, charged at its worst, and the sum still holds
    info = infos[-1]
    assert info["reward_velocity"] == pytest.approx(-400.0 * 0.5**2)
    assert info["reward_stability"] == pytest.approx(-1000.0 * 0.09**2)
    assert info["reward_termination"] == pytest.approx(-3 * WORST_CYCLE_COST)
    assert ended == pytest.approx(sum(info[f"reward_{name}"] for name in REWARD_TERMS))
    e.close()


def test_a_late_fall_still_costs_more_than_staying_up():
    # Falling in the last cycle cuts nothing off, yet costs W + fall_penalty: more than the
    # worst cycle that stays up.
    e = DogzillaGaitEnv(max_cycles=1, fall_tilt_deg=0.1)  # any tilt is a fall
    e.reset(seed=0)
    _, reward, terminated, _, info = e.step_params(POOR_GAIT)
    assert terminated and info["reward_termination"] == 0.0
    assert reward == pytest.approx(-WORST_CYCLE_COST - e.fall_penalty)
    e.close()


def test_instability_ends_cleanly_with_reason():
    e = DogzillaGaitEnv(max_cycles=5)
    e.reset(seed=0)
    e.data.qvel[:] = 1e12  # MuJoCo flags this and would silently reset the state
    mujoco.mj_forward(e.model, e.data)
    obs, reward, terminated, _, info = e.step(np.zeros(4, dtype=np.float32))
    assert terminated
    assert info["termination_reason"].startswith(("mujoco_warning", "nan_state"))
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)
    # charged at least like a fall in the same cycle (see the return test below)
    assert reward <= -5 * WORST_CYCLE_COST - e.fall_penalty + 1e-9
    e.close()


def test_truncates_after_max_cycles():
    e = DogzillaGaitEnv(max_cycles=2, period_s=0.4)
    e.reset(seed=0)
    _, _, term1, trunc1, _ = e.step(np.zeros(4, dtype=np.float32))
    _, _, term2, trunc2, _ = e.step(np.zeros(4, dtype=np.float32))
    assert not trunc1 and trunc2 and not (term1 or term2)
    e.close()


def test_thesis_baseline_walks_forward_without_falling():
    gait = load_gait_file("configs/gaits/thesis.json")
    e = DogzillaGaitEnv(max_cycles=10, control_period_s=gait.sample_period_s)
    e.reset(seed=0)
    speeds = []
    for _ in range(10):
        _, _, terminated, _, info = e.step_params(gait.params)
        assert not terminated, info.get("termination_reason")
        speeds.append(info["speed_mps"])
    e.close()
    assert np.mean(speeds[1:]) > 0.0
    # the body cannot outrun what the feet command (eq. 13 stride over period) by much
    assert np.mean(speeds[1:]) < 1.5 * gait.params.kinematic_speed_mps + 0.01


def test_observation_finite_and_in_space(env):
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))


def test_step_params_accepts_any_valid_gait(env):
    env.reset(seed=0)
    params = GaitParams(xs_mm=-10, xg_mm=10, zm_mm=10, beta=0.8, period_s=0.5)
    _, _, _, _, info = env.step_params(params)
    assert info["params"]["xs_mm"] == -10
    assert info["kinematic_speed_mps"] == pytest.approx(0.020 / 0.8 / 0.5)


def test_render_rgb_array():
    e = DogzillaGaitEnv(max_cycles=1, render_mode="rgb_array", render_width=64, render_height=48)
    e.reset(seed=0)
    frame = e.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 1.0
    e.close()


def test_fast_render_quality_drops_shadows_and_reflections():
    frames = {}
    for quality in ("full", "fast"):
        e = DogzillaGaitEnv(render_mode="rgb_array", render_width=160, render_height=120,
                            render_quality=quality)  # fmt: skip
        e.reset(seed=0)
        frames[quality] = e.render().astype(float)
        flags = e._renderer.scene.flags
        assert flags[mujoco.mjtRndFlag.mjRND_SHADOW] == (quality == "full")
        assert flags[mujoco.mjtRndFlag.mjRND_REFLECTION] == (quality == "full")
        e.close()
    assert frames["fast"].shape == frames["full"].shape
    # the same scene from the same camera, without the shadow and the reflective floor
    assert np.abs(frames["full"] - frames["fast"]).mean() > 2.0
    np.testing.assert_array_equal(frames["full"][:5], frames["fast"][:5])  # the sky
    with pytest.raises(ConfigError, match="render_quality"):
        DogzillaGaitEnv(render_quality="ultra")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"target_speed_mps": -0.1},
        {"target_speed_mps": float("inf")},
        {"target_speed_range_mps": (0.05, 0.9)},
        {"target_speed_range_mps": (0.2, 0.1)},
    ],
)
def test_target_speed_outside_the_forward_range_is_refused(kwargs):
    with pytest.raises(ConfigError, match="target_speed"):
        DogzillaGaitEnv(**kwargs)


def test_reset_refuses_a_bad_target_speed(env):
    with pytest.raises(ConfigError, match="outside"):
        env.reset(seed=0, options={"target_speed_mps": -1.0})
