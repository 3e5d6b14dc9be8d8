"""Shared helpers of the training tests: tiny configs and a CLI runner."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import List

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]

# Small enough for seconds, big enough for two PPO updates and two evaluations.
TINY_TRAIN = {
    "seed": 3,
    "eval_freq_timesteps": 128,
    "checkpoint_freq_timesteps": 128,
    "env": {"target_speed_range_mps": [0.05, 0.15], "max_cycles": 4},
    "ppo": {
        "n_timesteps": 256,
        "n_envs": 2,
        "vec_env": "subproc",
        "n_steps": 64,
        "batch_size": 32,
        "n_epochs": 2,
        "normalize": True,
        "policy_kwargs": {"net_arch": [16, 16]},
    },
    "eval": {"target_speeds_mps": [0.05, 0.15], "seed": 100000, "episodes": 1, "cycles": 3},
    "gait_export": {"cycles": 3, "average_last": 2},
}

TINY_SEARCH = {
    "seed": 1,
    "search": {"sampler": "cmaes", "n_trials": 6, "cycles": 2, "warmup_cycles": 1},
    "eval": {"target_speeds_mps": [0.05, 0.10], "seed": 100000, "episodes": 1, "cycles": 3},
}


def cli(*args: str, timeout: float = 240, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``python -m dogzilla_gait ARGS`` in the repository; fail with its output."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
        )
    return proc


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def tiny_train_config(tmp_path_factory) -> Path:
    return write_yaml(tmp_path_factory.mktemp("cfg") / "tiny_train.yaml", TINY_TRAIN)


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory, tiny_train_config) -> Path:
    """One finished tiny training run, shared by the tests that only read it."""
    out = tmp_path_factory.mktemp("runs") / "tiny"
    cli("train", "--config", str(tiny_train_config), "--out", str(out), "--no-progress")
    return out


def metrics_rows(run_dir: Path) -> List[List[str]]:
    import csv

    with open(run_dir / "metrics.csv", newline="") as handle:
        return list(csv.reader(handle))
