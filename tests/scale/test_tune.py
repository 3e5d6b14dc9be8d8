"""`dogzilla-gait tune`: PPO hyperparameters on short runs, the best set as a ready config."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
TINY = [
    "--set", "tune.n_trials=2", "--set", "tune.n_timesteps=64", "--set", "tune.sampler=random",
    "--set", "tune.space={learning_rate: {low: 1.0e-4, high: 1.0e-3, log: true}, "
    "net_arch: {choices: ['16,16', '32,32']}}",
    "--set", "base_overrides=[ppo.n_envs=1, ppo.vec_env=dummy, ppo.n_steps=32, "
    "ppo.batch_size=32, ppo.n_epochs=1, eval.cycles=2, 'eval.target_speeds_mps=[0.1]', "
    "gait_export.cycles=2, gait_export.average_last=1, eval_freq_timesteps=64, "
    "checkpoint_freq_timesteps=1000]",
]  # fmt: skip


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )


def test_tune_writes_a_ready_train_config(tmp_path):
    out = tmp_path / "tune"
    result = run("tune", "--config", "configs/tune.yaml", "--out", str(out), *TINY)
    assert result.returncode == 0, result.stderr
    best = out / "best_ppo.yaml"
    doc = yaml.safe_load(best.read_text())
    # the tuned values went in; the budget is the base config's, not the short trials'
    assert 1e-4 <= doc["ppo"]["learning_rate"] <= 1e-3
    assert doc["ppo"]["policy_kwargs"]["net_arch"] in ([16, 16], [32, 32])
    base = yaml.safe_load((REPO / "configs" / "quickstart.yaml").read_text())
    assert doc["ppo"]["n_timesteps"] == base["ppo"]["n_timesteps"]
    from dogzilla_gait.train import config

    loaded = config.load(config.TrainConfig, best)  # a config `train --config` accepts
    assert loaded.ppo.n_envs == 1
    assert len(list((out / "trials").iterdir())) == 2
    show = run("study", "show", "--storage", f"sqlite:///{out / 'tune.db'}", "--study", "tune")
    assert show.returncode == 0, show.stderr
    assert "tune" in show.stdout and "learning_rate" in show.stdout
    for stderr in (result.stderr, show.stderr):  # Optuna's "experimental": nothing to act on
        assert "ExperimentalWarning" not in stderr, stderr


def test_tune_refuses_an_unknown_hyperparameter(tmp_path):
    result = run(
        "tune", "--config", "configs/tune.yaml", "--out", str(tmp_path / "t"),
        "--set", "tune.space={warp_factor: {low: 1, high: 2}}",
    )  # fmt: skip
    assert result.returncode != 0
    assert "warp_factor" in result.stderr and "Traceback" not in result.stderr


def test_study_show_names_the_missing_study(tmp_path):
    import optuna

    url = f"sqlite:///{tmp_path / 'empty.db'}"
    optuna.create_study(study_name="other", storage=url)
    result = run("study", "show", "--storage", url, "--study", "x")
    assert result.returncode != 0
    assert "no study named 'x'" in result.stderr and "Traceback" not in result.stderr
    assert "studies there: other" in result.stderr
