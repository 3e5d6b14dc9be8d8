"""Shared by the evaluation tests: a tiny gait file, the CLI, one report and one trained run.

Rendering is offscreen (``MUJOCO_GL=egl``, set here and in tests/conftest.py). Everything
runs tiny: 160x120 frames, two cycles of a 0.4 s gait. The CLI runs once into a report
folder and once on a run directory (module-scoped fixtures, shared by the tests).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from dogzilla_gait.policies.gait import GaitParams  # noqa: E402
from dogzilla_gait.policies.gait_file import GaitFile, save_gait_file  # noqa: E402

WIDTH, HEIGHT = 160, 120
CYCLES = 2
PERIOD_S = 0.4
FPS = 30.0
ENV = dict(os.environ, MUJOCO_GL="egl")


def gait_file(directory: Path) -> Path:
    gait = GaitFile(
        params=GaitParams(period_s=PERIOD_S, xs_mm=-15.0, xg_mm=15.0),
        sample_period_s=0.02,
        target_speed_mps=0.10,
        source="test",
    )
    return save_gait_file(directory / "gait.json", gait)


def cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", *map(str, args)],
        cwd=cwd,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    gait = gait_file(root)
    result = cli(
        "evaluate",
        "--gait",
        gait,
        "--cycles",
        CYCLES,
        "--report",
        root / "rep",
        "--video",
        root / "v.mp4",
        "--json",
        root / "m.json",
        "--video-size",
        f"{WIDTH}x{HEIGHT}",
        cwd=root,
    )
    assert result.returncode == 0, result.stderr
    return root, result


def _expected_frames() -> int:
    steps = int(round(PERIOD_S / 0.002))
    stride = int(round(1.0 / (FPS * 0.002)))
    return CYCLES * len(range(0, steps, stride))


def expected_frames() -> int:
    """Video frames of CYCLES cycles at FPS (the renderer's frame stride of 2 ms steps)."""
    steps = int(round(PERIOD_S / 0.002))
    stride = int(round(1.0 / (FPS * 0.002)))
    return CYCLES * len(range(0, steps, stride))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    pytest.importorskip("stable_baselines3", reason="needs the train extra")
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train import ppo

    overrides = [
        "ppo.n_timesteps=16", "ppo.n_envs=1", "ppo.vec_env=dummy", "ppo.n_steps=16",
        "ppo.batch_size=8", "ppo.n_epochs=1", "eval_freq_timesteps=100000",
        f"env.period_s={PERIOD_S}", f"env.max_cycles={CYCLES}", "eval.target_speeds_mps=[0.1]",
        f"eval.cycles={CYCLES}", f"gait_export.cycles={CYCLES}", "gait_export.average_last=1",
    ]  # fmt: skip
    config = train_config.load(train_config.TrainConfig, None, overrides)
    run = tmp_path_factory.mktemp("runs") / "tiny"
    record = ppo.train(config, run, command="test", progress=False, evaluate_during=False)
    assert record["status"] == "finished"
    return run


@pytest.fixture(scope="module")
def run_report(run_dir):
    result = cli(
        "evaluate", run_dir, "--cycles", CYCLES, "--target-speed", 0.1,
        "--video-size", f"{WIDTH}x{HEIGHT}", cwd=run_dir.parent,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return run_dir / "report", result


@pytest.fixture(scope="module")
def chromium() -> str:
    """Debian's Chromium, installed by the test when missing (skips only without apt-get)."""
    from tests.debian import find_or_install

    path, why = find_or_install("chromium", "chromium", "chromium-browser")
    if path is None:
        pytest.skip(f"needs Chromium, which could not be installed here ({why})")
    return path
