"""Contract tests of DogzillaResidual-v0: checkers, reward sum, falling, what it observes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dogzilla_gait  # noqa: F401  (registers the envs)
from dogzilla_gait.envs.residual_env import REWARD_TERMS, DogzillaResidualEnv, gravity_roll_pitch
from dogzilla_gait.envs.sim import Simulation
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies import residual_obs
from dogzilla_gait.policies.gait_file import load_gait_file
from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM

REPO = Path(__file__).resolve().parents[2]


def _episode(env, action, seed=0, options=None, ticks=None):
    obs, info = env.reset(seed=seed, options=options)
    total, infos = 0.0, []
    for _ in range(ticks or env.max_ticks):
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        infos.append((reward, info))
        if terminated or truncated:
            break
    return total, infos, terminated


def test_registered_with_gymnasium():
    e = gym.make("DogzillaResidual-v0", max_duration_s=0.1)
    obs, _ = e.reset(seed=1)
    assert e.observation_space.contains(obs)
    e.close()


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    e = DogzillaResidualEnv(max_duration_s=0.2)
    check_env(e, skip_render_check=True)


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    e = DogzillaResidualEnv(max_duration_s=0.2, servo_readback=True)
    check_env(e, warn=True)


def test_reward_is_sum_of_named_terms_every_tick():
    e = DogzillaResidualEnv(max_duration_s=1.5, disturb=True)
    rng = np.random.default_rng(0)
    obs, _ = e.reset(seed=3)
    cycle_ends = 0
    for _ in range(e.max_ticks):
        obs, reward, terminated, truncated, info = e.step(rng.uniform(-1, 1, 13))
        terms = [info[f"reward_{k}"] for k in REWARD_TERMS]
        assert reward == pytest.approx(sum(terms), abs=1e-12)
        cycle_ends += info["reward_stability"] != 0.0
        if terminated or truncated:
            break
    assert truncated and cycle_ends >= 2  # fast.json's 0.65 s cycles, and the part cycle


def test_stability_term_is_the_thesis_cost_of_the_cycle():
    """At a cycle's end: -w_s · (S_ref - S_average)² for each of the cycle's ticks."""
    e = DogzillaResidualEnv(max_duration_s=2.0)
    _, infos, _ = _episode(e, np.zeros(13))
    ends = [info for _, info in infos if "cycle_ticks" in info]
    assert ends
    for info in ends:
        ds = e.stability_ref_m - info["cycle_margin_mean_clipped_m"]
        expected = -e.stability_weight * ds**2 * info["cycle_ticks"]
        assert info["reward_stability"] == pytest.approx(expected)
    # A whole cycle of fast.json's 0.10 m/s row is its period in 20 ms ticks.
    period = e.params.period_s
    assert ends[0]["cycle_ticks"] == math.ceil(period / 0.02 - 1e-9)


def test_a_tilted_start_returns_less_than_a_poor_but_standing_episode():
    e = DogzillaResidualEnv(max_duration_s=2.0, target_speed_mps=0.25)
    # Poor: the phase runs as slow as it may and the feet are pulled back, far from 0.25 m/s.
    poor = np.zeros(13)
    poor[-1] = -1.0
    poor[0:12:3] = -1.0
    standing, infos, fell = _episode(e, poor, options={"target_speed_mps": 0.25})
    assert not fell
    assert infos[-1][1]["speed_avg_mps"] < 0.20  # 0.05 m/s or more below the target
    tilted, infos, fell = _episode(e, np.zeros(13), options={"initial_roll_deg": 100.0})
    assert fell and infos[-1][1]["termination_reason"] == "fall"
    assert len(infos) == 1
    assert tilted < standing - e.fall_penalty
    # The fall charged W for its tick and for every tick it cut off.
    w = e.worst_tick_cost
    assert tilted == pytest.approx(-w * e.max_ticks - e.fall_penalty)


def test_zero_residual_walks_the_gait_files_speed():
    """With no residual the env replays the tuned gait: the gait file's measured speed."""
    gait = load_gait_file(REPO / "configs/gaits/fast.json")
    speed, row = gait.nearest_row(0.10)
    doc = json.loads((REPO / "configs/gaits/fast.json").read_text())
    e = DogzillaResidualEnv(max_duration_s=4.0, target_speed_mps=0.10)
    _, infos, fell = _episode(e, np.zeros(13))
    assert not fell
    late = [info["speed_mps"] for _, info in infos[len(infos) // 2 :]]
    recorded = next(r for r in doc["per_speed"] if r["target_speed_mps"] == speed)
    assert np.mean(late) == pytest.approx(recorded["metrics"]["mean_speed_mps"], rel=0.15)


def test_feet_stay_inside_the_leg_limit_at_the_largest_residuals():
    e = DogzillaResidualEnv(max_duration_s=0.6, residual_mm=(20.0, 20.0, 20.0))
    e.reset(seed=0)
    for sign in (1.0, -1.0):
        _, _, _, _, info = e.step(np.full(13, sign))
        feet = info["feet_mm"]
        assert np.all(feet >= LEG_LIMIT_MM[:, 0] - 1e-9) and np.all(
            feet <= LEG_LIMIT_MM[:, 1] + 1e-9
        )


def test_observation_is_the_builders_from_mujocos_own_imu_readings():
    """The env observes exactly residual_observation of the IMU, ``obs_latency_ticks`` late.

    The readings are taken independently here: roll and pitch of MuJoCo's IMU quaternion
    sensor (flat ground: ZYX Euler angles, Simulation.roll_pitch), as float32 degrees.
    """
    latency = 2
    e = DogzillaResidualEnv(max_duration_s=1.0, obs_latency_ticks=latency, servo_readback=True)
    obs, _ = e.reset(seed=0)
    quat_adr = e._ids.sensors["imu_quat"]

    def reading():
        roll, pitch = Simulation.roll_pitch(e.data.sensordata[quat_adr])
        servos = e.data.sensordata[e._ids.joint_pos_adr].copy()
        imu = np.array([math.degrees(roll), math.degrees(pitch)], dtype=np.float32)
        return imu.astype(np.float64), servos

    readings = [reading()] * (latency + 1)  # before the first tick: the reset reading
    # Entries 7..19 are the action sent last (after roll, pitch, their rates, the speed and
    # the phase's sine and cosine): none yet at reset, then each tick's, undelayed.
    np.testing.assert_array_equal(obs[7:20], np.zeros(13))
    rng = np.random.default_rng(1)
    for _ in range(30):
        action = rng.uniform(-1, 1, 13).astype(np.float32)
        obs, *_ = e.step(action)
        readings.append(reading())
        seen, before = readings[-1 - latency], readings[-2 - latency]
        expected = residual_obs.residual_observation(
            seen[0], before[0], 0.02, e.target_speed, e.phase, action, seen[1]
        )
        np.testing.assert_array_equal(obs, expected)
        np.testing.assert_array_equal(obs[7:20], action)


def test_observation_delay_is_the_configured_number_of_ticks():
    """Same world, same actions: the IMU part with latency 3 is that of latency 0, 3 ticks on."""
    actions = np.random.default_rng(2).uniform(-1, 1, (25, 13))

    def imu_part(latency):
        e = DogzillaResidualEnv(obs_latency_ticks=latency)
        obs, _ = e.reset(seed=5)
        rows = [obs[:4]]
        for a in actions:
            obs, *_ = e.step(a)
            rows.append(obs[:4])
        return np.array(rows)

    now, late = imu_part(0), imu_part(3)
    np.testing.assert_array_equal(late[4:, :2], now[1:-3, :2])  # angles, 3 ticks late
    np.testing.assert_array_equal(late[4:, 2:], now[1:-3, 2:])  # and their rates


def test_imu_attitude_against_gravity_equals_euler_angles_on_flat_ground():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        expected = Simulation.roll_pitch(q)
        got = gravity_roll_pitch(q, np.array([0.0, 0.0, 1.0]))
        assert got == pytest.approx(expected, abs=1e-9)


def test_same_seed_same_episode_in_disturbed_worlds():
    def run(seed):
        e = DogzillaResidualEnv(max_duration_s=0.5, disturb=True, randomize=True)
        obs, _ = e.reset(seed=seed)
        out = [obs]
        for a in np.linspace(-1, 1, 10):
            obs, r, *_ = e.step(np.full(13, a))
            out.append(np.append(obs, r))
        return np.concatenate(out)

    first, again, other = run(7), run(7), run(8)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"residual_mm": (30.0, 0.0, 0.0)},
        {"phase_rate_range": 1.0},
        {"residual_mm": (0.0, 0.0, 0.0), "phase_rate_range": 0.0},
        {"control_period_s": 0.021},
        {"obs_latency_ticks": -1},
        {"disturbances": {"slope_deg": [0, 1]}},
    ],
)
def test_bad_arguments_are_refused(kwargs):
    with pytest.raises(ConfigError):
        DogzillaResidualEnv(**kwargs)


def test_the_nominal_model_is_the_gait_envs_physics():
    """The payload body the env adds is massless: the nominal robot weighs what it did."""
    plain = Simulation()
    e = DogzillaResidualEnv()
    assert mujoco.mj_getTotalmass(e.model) == pytest.approx(mujoco.mj_getTotalmass(plain.model))
