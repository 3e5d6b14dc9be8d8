"""Subprocess smoke runs of ``train``: artifacts, evaluate, resume, Ctrl-C, reproducibility."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.policies.gait_file import load_gait_file, model_hash
from tests.train.conftest import REPO, TINY_TRAIN, cli, metrics_rows

ARTIFACTS = (
    "config.yaml",
    "run.json",
    "model.zip",
    "vecnormalize.pkl",
    "best_model.zip",
    "best_vecnormalize.pkl",
    "metrics.csv",
    "learning_curve.png",
    "best_gait.json",
)


def test_train_writes_every_artifact(trained_run):
    for name in ARTIFACTS:
        assert (trained_run / name).is_file(), name
    assert list((trained_run / "tb").rglob("events.out.tfevents.*")), "no TensorBoard log"
    ckpts = sorted(p.name for p in (trained_run / "checkpoints").iterdir())
    assert "step_128.zip" in ckpts and "step_128_vecnormalize.pkl" in ckpts
    assert (trained_run / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    record = json.loads((trained_run / "run.json").read_text())
    assert record["status"] == "finished" and record["seed"] == TINY_TRAIN["seed"]
    assert record["progress"]["timesteps"] == 256
    assert "train" in record["command"] and "--config" in record["command"]
    assert record["git"]["commit"] is None or len(record["git"]["commit"]) == 40
    # 256 cycles of 0.6 s plus 0.3 s of settling per episode (4 cycles, fewer on a fall)
    resets = (record["progress"]["sim_s"] - 256 * 0.6) / 0.3
    assert resets == pytest.approx(round(resets), abs=1e-6) and 64 <= round(resets) <= 256
    rows = metrics_rows(trained_run)
    assert [r[0] for r in rows[1:]] == ["0", "128", "256"]
    assert not list(trained_run.glob(".*.tmp*")), "a temporary file was left behind"


def test_resolved_config_has_every_key(trained_run):
    import yaml

    resolved = yaml.safe_load((trained_run / "config.yaml").read_text())
    assert resolved["ppo"]["n_steps"] == 64
    assert resolved["ppo"]["gamma"] == 0.9  # a default, written down
    assert resolved["env"]["velocity_weight"] == 400.0
    assert resolved["env"]["target_speed_range_mps"] == [0.05, 0.15]


def test_best_gait_is_a_gait_table_that_evaluate_reads(trained_run):
    gait = load_gait_file(trained_run / "best_gait.json")
    assert gait.speeds == [0.05, 0.15]
    assert gait.sample_period_s == pytest.approx(0.02)  # the env's control_period_s
    assert gait.model_hash == model_hash()
    proc = cli("evaluate", "--gait", str(trained_run / "best_gait.json"), "--cycles", "2")
    assert "0.050" in proc.stdout and "0.150" in proc.stdout


def test_best_gait_is_the_policy_steady_state(trained_run):
    """Each row is the mean of the parameters the policy chose in its last cycles."""
    from dogzilla_gait.envs.evaluate import evaluate_params
    from dogzilla_gait.train.policy import load_run

    run = load_run(trained_run, which="best")
    env = run.make_env(target_speed_range_mps=None, max_cycles=3)
    chosen = []

    def chooser(obs, params):
        choice = env.action_to_params(run.predict(obs))
        chosen.append(choice)
        return choice

    gait = load_gait_file(trained_run / "best_gait.json")
    for speed in (0.05, 0.15):
        chosen.clear()
        evaluate_params(env, env.base_params, speed, seed=100000, cycles=3, chooser=chooser)
        expected = np.mean([[p.xs_mm, p.xg_mm, p.zm_mm, p.beta] for p in chosen[-2:]], axis=0)
        row = gait.params_for_speed(speed)
        got = [row.xs_mm, row.xg_mm, row.zm_mm, row.beta]
        np.testing.assert_allclose(got, expected, atol=1e-3)
    env.close()


def test_predict_applies_the_saved_normalisation(trained_run):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
    from dogzilla_gait.train.policy import load_run

    run = load_run(trained_run, which="last")
    env = run.make_env()
    obs, _ = env.reset(seed=5)
    sb3 = VecNormalize.load(str(trained_run / "vecnormalize.pkl"), DummyVecEnv([DogzillaGaitEnv]))
    assert not np.allclose(sb3.obs_rms.mean, 0.0)  # statistics were learned
    expected, _ = run.model.predict(sb3.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(run.predict(obs), expected, atol=1e-6)
    raw, _ = run.model.predict(obs, deterministic=True)
    assert not np.allclose(run.predict(obs), raw)
    assert run.env_kwargs["max_cycles"] == 4 and run.config.seed == TINY_TRAIN["seed"]
    env.close()


def test_load_run_refuses_corrupt_or_missing_artifacts(trained_run, tmp_path):
    from dogzilla_gait.train.policy import load_run

    broken = tmp_path / "broken"
    shutil.copytree(trained_run, broken)
    (broken / "best_model.zip").write_bytes(b"not a zip")
    with pytest.raises(ArtifactError, match="best_model.zip"):
        load_run(broken, which="best")
    (broken / "vecnormalize.pkl").unlink()
    with pytest.raises(ArtifactError, match="vecnormalize.pkl"):
        load_run(broken, which="last")
    with pytest.raises(ArtifactError):
        load_run(tmp_path / "nowhere")


def test_existing_run_dir_is_refused(trained_run, tiny_train_config):
    before = (trained_run / "model.zip").stat().st_mtime_ns
    proc = cli("train", "--config", str(tiny_train_config), "--out", str(trained_run), check=False)
    assert proc.returncode == 2 and "exists already" in proc.stderr and "--resume" in proc.stderr
    assert (trained_run / "model.zip").stat().st_mtime_ns == before


def test_same_config_and_seed_same_first_evaluations(trained_run, tiny_train_config, tmp_path):
    out = tmp_path / "again"
    overrides = ["--set", "ppo.n_timesteps=128"]  # only the first two evaluations
    cli("train", "--config", str(tiny_train_config), "--out", str(out), "--no-progress", *overrides)
    first, second = metrics_rows(trained_run), metrics_rows(out)
    wall = first[0].index("wall_s")
    strip = [[c for i, c in enumerate(r) if i != wall] for r in first[1:3]]
    again = [[c for i, c in enumerate(r) if i != wall] for r in second[1:3]]
    assert strip == again
    assert first[2][first[0].index("score")] != first[1][first[0].index("score")]  # it learned


def test_resume_continues_from_the_saved_step_count(trained_run, tmp_path):
    from stable_baselines3 import PPO

    run = tmp_path / "resumed"
    shutil.copytree(trained_run, run)
    cli("train", "--resume", str(run), "--set", "ppo.n_timesteps=384", "--no-progress")
    record = json.loads((run / "run.json").read_text())
    assert record["status"] == "finished" and record["progress"]["timesteps"] == 384
    assert record["resumed"][0]["from_timesteps"] == 256
    assert [r[0] for r in metrics_rows(run)[1:]] == ["0", "128", "256", "384"]
    assert PPO.load(run / "model.zip", device="cpu").num_timesteps == 384
    assert (run / "checkpoints" / "step_384.zip").exists()
    proc = cli("train", "--resume", str(run), "--seed", "4", check=False)
    assert proc.returncode == 2 and "--resume" in proc.stderr


def test_the_progress_bar_total_is_the_steps_ppo_runs(trained_run, tmp_path):
    """PPO collects whole rollouts: 2 envs x 64 steps = 128 per rollout, so asking for 300
    from 256 runs one more rollout, to 384, and the bar must count to that, not past 300."""
    run = tmp_path / "longer"
    shutil.copytree(trained_run, run)
    proc = cli("train", "--resume", str(run), "--set", "ppo.n_timesteps=300")
    counts = re.findall(r"(\d+)/(\d+) ", proc.stderr.replace("\r", "\n"))
    assert counts and counts[-1] == ("384", "384"), proc.stderr[-500:]
    assert json.loads((run / "run.json").read_text())["progress"]["timesteps"] == 384


@pytest.mark.parametrize("vec_env", ["subproc", "workers"])
def test_sigint_leaves_a_resumable_run(tiny_train_config, tmp_path, vec_env):
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "dogzilla_gait", "train", "--config", str(tiny_train_config)]
    cmd += ["--out", str(out), "--set", "ppo.n_timesteps=100000", "--set", "eval_freq_timesteps=0"]
    cmd += ["--set", f"ppo.vec_env={vec_env}"]
    # its own process group, so the signal reaches main process and env workers alike, as
    # a terminal's Ctrl-C does
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            # the first checkpoint (step 128) shows training is under way
            if (out / "checkpoints" / "step_128.zip").exists():
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        else:
            pytest.fail("training did not reach its first checkpoint")
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "--resume" in stderr
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "interrupted"
    steps = record["progress"]["timesteps"]
    assert 128 <= steps < 100000
    assert (out / f"checkpoints/step_{steps}.zip").exists() and (out / "vecnormalize.pkl").exists()
    assert (out / "best_gait.json").exists()
    cli("train", "--resume", str(out), "--set", f"ppo.n_timesteps={steps + 64}", "--no-progress")
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "finished" and record["progress"]["timesteps"] >= steps + 64
