"""DogzillaCommand-v0: the env contract, its observation from the pure builder, its gaits the
pure map's, and a tiny training through the CLI exported for the robot."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from dogzilla_gait.envs import COMMAND_ENV_ID, register_envs
from dogzilla_gait.envs.command_env import COMMAND_REWARD_TERMS, DogzillaCommandEnv
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies import command_gait, command_obs
from dogzilla_gait.policies.actor import load_policy
from dogzilla_gait.train import config as train_config
from dogzilla_gait.train.policy import load_run
from tests.train.conftest import REPO, cli

TINY = [
    "ppo.n_timesteps=256",
    "ppo.n_steps=64",
    "ppo.batch_size=32",
    "ppo.n_epochs=2",
    "ppo.vec_env=dummy",
    "ppo.policy_kwargs.net_arch=[16, 16]",
    "eval_freq_timesteps=128",
    "checkpoint_freq_timesteps=128",
    "env.max_half_cycles=6",
    "eval.episodes=2",
]


@pytest.fixture(scope="module")
def env():
    e = DogzillaCommandEnv(max_half_cycles=4)
    yield e
    e.close()


def test_the_env_passes_gymnasiums_checker():
    e = DogzillaCommandEnv(max_half_cycles=3)
    check_env(e, skip_render_check=True)
    e.close()


def test_the_id_is_registered():
    register_envs()
    e = gymnasium.make(COMMAND_ENV_ID, max_half_cycles=2)
    assert e.observation_space.shape == (19,) and e.action_space.shape == (9,)
    e.close()


def test_the_reward_is_the_sum_of_its_terms_and_the_gait_the_pure_maps(env):
    obs, _ = env.reset(seed=3)
    previous = None
    rng = np.random.default_rng(3)
    for half in range(4):
        action = rng.uniform(-1, 1, 9).astype(np.float32)
        expected = command_gait.half_cycle_gait(env.command, action, previous, half)
        obs, reward, terminated, truncated, info = env.step(action)
        previous = expected
        assert reward == pytest.approx(sum(info[f"reward_{t}"] for t in COMMAND_REWARD_TERMS))
        np.testing.assert_allclose(info["strokes_mm"], expected.strokes_mm)
        assert info["zm_mm"] == pytest.approx(expected.zm_mm)
        assert np.isfinite(obs).all()
        if terminated or truncated:
            break
    assert truncated or terminated


def test_the_observation_is_the_pure_builders_on_the_same_readings(env):
    env.reset(seed=5, options={"command": (0.1, 0.05, 0.8)})
    start_yaw = env._yaw_deg  # the heading at the reset, the reference's start
    action = np.full(9, 0.3, dtype=np.float32)
    obs, *_ = env.step(action)
    rows = env.last_rollout["sensordata"]
    quat = env.sim.unpack(rows[len(rows) - 1 - env.substeps][None])["quat"][0]
    # the IMU's own numbers: yaw from the quaternion, roll and pitch on flat ground
    w, x, y, z = quat
    yaw = np.degrees(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    roll, pitch = (np.degrees(v) for v in env.sim.roll_pitch(quat))
    read_s = (len(command_gait.half_cycle_ticks(0)) - 1) * 0.02
    reference = command_obs.advance_reference_deg(start_yaw, 0.8, read_s)
    tick = len(command_gait.half_cycle_ticks(0))
    expected = command_obs.command_observation(
        (0.1, 0.05, 0.8),
        (roll, pitch, yaw),
        start_yaw,
        reference,
        read_s,
        tick * 0.02 / 0.3,
        action,
        env.world.latency_s,
    )
    np.testing.assert_allclose(obs, expected, atol=1e-4)
    assert not any(f.privileged for f in env.observation_fields)


def test_a_drawn_command_is_drawn_again_and_each_half_is_judged_on_its_own():
    e = DogzillaCommandEnv(max_half_cycles=6, command_every_half_cycles=2)
    try:
        obs, _ = e.reset(seed=11)
        ran, seen, scale = [], [], np.array([0.2, 0.1, 1.0])  # command_obs's scales
        zero = np.zeros(9, dtype=np.float32)
        for _ in range(5):
            seen.append(np.round(obs[:3] * scale, 6))
            obs, _, _, _, info = e.step(zero)
            ran.append(np.round(info["command"], 6))
            # the tracking error is the walked twist against the command that ran
            assert info["vx_error_mps"] == pytest.approx(info["command"][0] - info["vx_mps"])
        np.testing.assert_allclose(ran, seen, atol=1e-6)  # each half runs what it saw
        assert (ran[0] == ran[1]).all() and (ran[2] == ran[3]).all() and (ran[4] != ran[3]).any()
        assert (ran[1] != ran[2]).any()
        # a given command is kept
        e.reset(seed=11, options={"command": (0.1, 0.0, 0.5)})
        kept = [e.step(zero)[4]["command"] for _ in range(4)]
        assert all(c == pytest.approx([0.1, 0.0, 0.5]) for c in kept)
    finally:
        e.close()


def test_a_negative_command_interval_is_refused():
    with pytest.raises(ConfigError, match="command_every_half_cycles = -1"):
        DogzillaCommandEnv(command_every_half_cycles=-1)


def test_a_table_row_runs_through_the_same_step(env):
    env.reset(seed=1, options={"command": (0.2, 0.0, 0.0)})
    row = {"gain_vx": 0.9, "gain_vy": 1.0, "gain_wz": 1.0, "zm_mm": 12.0}
    _, _, _, _, info = env.step_row(row)
    np.testing.assert_allclose(
        np.array(info["strokes_mm"])[:, 0], 0.2 * 0.9 * 0.6 * 0.3 * 1000, atol=1e-6
    )


def test_another_sample_period_is_refused():
    with pytest.raises(ConfigError, match="control_period_s"):
        DogzillaCommandEnv(control_period_s=0.034)


@pytest.fixture(scope="module")
def command_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "commands"
    args = ["train", "--config", str(REPO / "configs/commands.yaml"), "--out", str(out)]
    for item in TINY:
        args += ["--set", item]
    cli(*args, "--no-progress")
    return out


def test_train_and_export_a_command_policy_equal_to_torch(command_run, tmp_path):
    record = json.loads((command_run / "run.json").read_text())
    assert record["status"] == "finished" and record["progress"]["timesteps"] >= 256
    path = tmp_path / "policy.npz"
    cli("export", str(command_run), "--policy", str(path))
    actor = load_policy(path)
    meta = actor.metadata
    config = train_config.load(train_config.TrainConfig, command_run / "config.yaml")
    e = config.make_env()
    assert meta["env_id"] == COMMAND_ENV_ID and meta["acts_every"] == "half_cycle"
    assert actor.obs_fields == [f.name for f in e.observation_fields]
    assert actor.action_fields == list(command_gait.ACTION_NAMES)
    run = load_run(command_run)
    obs, _ = e.reset(seed=11)
    rows = [obs]
    while len(rows) < 200:
        obs, _, terminated, truncated, _ = e.step(run.predict(obs, deterministic=False))
        rows.append(obs)
        if terminated or truncated:
            obs, _ = e.reset()
            rows.append(obs)
    e.close()
    recorded = np.array(rows, dtype=np.float32)
    venv = VecNormalize.load(
        str(command_run / "best_vecnormalize.pkl"), DummyVecEnv([run.make_env])
    )
    try:
        torch_action, _ = run.model.predict(venv.normalize_obs(recorded), deterministic=True)
    finally:
        venv.close()
    assert np.max(np.abs(actor.act(recorded) - torch_action)) <= 1e-5
