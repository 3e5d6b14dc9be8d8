"""Training DogzillaResidual-v0 from the CLI, and exporting its policy for the robot."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from dogzilla_gait.envs.residual_env import DogzillaResidualEnv
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.actor import load_policy
from dogzilla_gait.train import config as train_config
from dogzilla_gait.train.policy import load_run
from tests.train.conftest import REPO, cli, write_yaml

# configs/residual.yaml itself, cut to a few hundred steps.
TINY = [
    "ppo.n_timesteps=256",
    "ppo.n_steps=64",
    "ppo.batch_size=32",
    "ppo.n_epochs=2",
    "ppo.policy_kwargs.net_arch=[16, 16]",
    "eval_freq_timesteps=128",
    "checkpoint_freq_timesteps=128",
    "env.max_duration_s=0.7",
    "eval.target_speeds_mps=[0.05, 0.15]",
]


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "residual"
    args = ["train", "--config", str(REPO / "configs/residual.yaml"), "--out", str(out)]
    for item in TINY:
        args += ["--set", item]
    proc = cli(*args, "--no-progress")
    return out, proc


def test_train_writes_a_run_directory_of_the_residual_env(residual_run):
    run_dir, proc = residual_run
    for name in ("config.yaml", "run.json", "model.zip", "vecnormalize.pkl", "metrics.csv"):
        assert (run_dir / name).exists(), name
    assert (run_dir / "best_model.zip").exists()
    assert not (run_dir / "best_gait.json").exists()  # a per-tick policy is no fixed gait
    resolved = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert resolved["env"]["id"] == "DogzillaResidual-v0"
    assert resolved["env"]["disturb"] is True
    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "finished" and record["progress"]["timesteps"] >= 256
    assert "--policy policy.npz" in proc.stdout


def test_export_policy_equals_the_torch_policy_on_recorded_observations(residual_run, tmp_path):
    run_dir, _ = residual_run
    path = tmp_path / "policy.npz"
    cli("export", str(run_dir), "--policy", str(path))
    actor = load_policy(path)
    meta = actor.metadata
    env = DogzillaResidualEnv(
        **train_config.load(train_config.TrainConfig, run_dir / "config.yaml").env_kwargs()
    )
    assert meta["env_id"] == env.env_id == "DogzillaResidual-v0"
    assert meta["acts_every"] == "control_tick" and meta["control_period_s"] == 0.02
    assert actor.obs_fields == [f.name for f in env.observation_fields]
    assert not any(f["privileged"] for f in meta["observation"]["fields"])
    assert actor.action_fields == list(env.action_fields)
    assert meta["trajectory_generator"]["per_speed"]  # the TG's gait table rides along
    # >= 1000 observations of the trained policy (sampled actions) in disturbed worlds.
    run = load_run(run_dir)
    obs, _ = env.reset(seed=11)
    rows = [obs]
    while len(rows) < 1000:
        obs, _, terminated, truncated, _ = env.step(run.predict(obs, deterministic=False))
        rows.append(obs)
        if terminated or truncated:
            obs, _ = env.reset()
            rows.append(obs)
    recorded = np.array(rows, dtype=np.float32)
    venv = VecNormalize.load(str(run_dir / "best_vecnormalize.pkl"), DummyVecEnv([run.make_env]))
    try:
        torch_action, _ = run.model.predict(venv.normalize_obs(recorded), deterministic=True)
    finally:
        venv.close()
    numpy_action = actor.act(recorded)
    assert np.max(np.abs(numpy_action - torch_action)) <= 1e-6


def test_export_out_refuses_a_residual_run(residual_run, tmp_path):
    run_dir, _ = residual_run
    proc = cli("export", str(run_dir), "--out", str(tmp_path / "g.json"), check=False)
    assert proc.returncode != 0 and "--policy" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "g.json").exists()


def test_configs_without_an_env_id_train_the_gait_env():
    config = train_config.load(train_config.TrainConfig, REPO / "configs/quickstart.yaml")
    assert config.env_id == "DogzillaGait-v1" and "id" not in config.env_kwargs()
    residual = train_config.load(train_config.TrainConfig, REPO / "configs/residual.yaml")
    assert isinstance(residual, train_config.ResidualTrainConfig)
    assert residual.env_id == "DogzillaResidual-v0"


def test_unknown_env_id_and_keys_are_named(tmp_path):
    bad = write_yaml(tmp_path / "a.yaml", {"env": {"id": "Moon-v0"}})
    with pytest.raises(ConfigError, match="Moon-v0"):
        train_config.load(train_config.TrainConfig, bad)
    wrong = write_yaml(tmp_path / "b.yaml", {"env": {"id": "DogzillaResidual-v0", "max_cycles": 3}})
    with pytest.raises(ConfigError, match="max_cycles"):
        train_config.load(train_config.TrainConfig, wrong)


def test_evaluate_a_residual_run_reports_the_world_and_the_residuals(residual_run, tmp_path):
    """``evaluate RUN_DIR`` on a residual run traces its policy in a held-out world: the
    report shows that world's values and pushes (as the world's own seed draws them) and
    the residuals per leg over time, inside their bounds."""
    import matplotlib.image

    from dogzilla_gait.envs import randomization
    from dogzilla_gait.policies.gait_file import load_gait_file

    run_dir, _ = residual_run
    report = tmp_path / "report"
    proc = cli(
        "evaluate", str(run_dir), "--world", "pushes-0.5Ns", "--cycles", "4",
        "--target-speed", "0.1", "--target-speed", "0.15", "--report", str(report),
    )  # fmt: skip
    assert "pushes-0.5Ns" in proc.stdout and (report / "report.html").is_file()
    doc = json.loads((report / "report.json").read_text())
    held = randomization.held_out_world("pushes-0.5Ns")
    gait = load_gait_file(REPO / "configs/gaits/fast.json")
    for episode, speed in zip(doc["episodes"], (0.10, 0.15)):
        duration = 4 * gait.params_for_speed(speed).period_s
        world = randomization.draw_world(
            held.ranges, np.random.default_rng(held.seed), 0.02, duration
        )
        assert doc["world"]["floor_friction"] == world.floor_friction == 1.0
        assert episode["target_speed_mps"] == speed
        ticks = round(episode["duration_s"] / 0.02)
        assert episode["pushes"] == sum(tick < ticks for tick, _, _ in world.pushes) >= 1
        assert 0 < episode["residual_max_mm"] <= 10.0 + 1e-9  # residual_mm: [10, 5, 10]
    html = (report / "report.html").read_text()
    first_tick, jx, jy = world.pushes[0]
    assert f"{jx:+.3f}" in html and f"{jy:+.3f}" in html and "pushes-0.5Ns" in html
    for name in ("residuals_0.png", "disturbance_0.png", "residuals_1.png", "disturbance_1.png"):
        image = matplotlib.image.imread(report / name)
        assert image.shape[0] > 400 and image.shape[1] > 600 and name in html
