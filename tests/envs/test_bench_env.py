"""``bench env`` compares like with like: the bare loop ends where the env ends."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from dogzilla_gait.envs.gait_env import DogzillaGaitEnv  # noqa: E402
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv  # noqa: E402
from dogzilla_gait.envs.step_timing import time_env  # noqa: E402


@pytest.mark.parametrize(
    "make, steps",
    [(lambda: DogzillaGaitEnv(max_cycles=10**9), 3), (lambda: DogzillaResidualEnv(), 40)],
)
def test_the_bare_loop_replays_the_envs_physics_step_by_step(make, steps):
    env = make()
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    result = time_env(env, steps, action, repeats=2)
    # interleaved step by step, the raw MjData reaches the env's state (to rounding: the
    # env steps in MuJoCo's rollout or in one multi-step call): the same physics was timed
    # on both sides, and a robot that walked, not one standing still
    assert result["final_qpos_gap"] < 1e-9
    assert abs(env.data.qpos[0]) > 1e-4
    assert len(result["ratios"]) == 2 and all(r > 0 for r in result["ratios"])
    assert result["physics_steps"] >= steps * 10  # at least a 20 ms tick of 2 ms steps each


REPO = Path(__file__).resolve().parents[2]


def test_bench_env_command_prints_each_envs_ratios(tmp_path):
    """The command's own run path, small: two cycles, 50 ticks, three rounds (~2 s)."""
    out = subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", "bench", "env", "--cycles", "2", "--ticks", "50",
         "--repeats", "3", "--json", str(tmp_path / "bench.json")],
        cwd=tmp_path,
        env=dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(REPO)),
        capture_output=True,
        text=True,
        timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "bench.json").read_text())
    assert list(doc) == ["DogzillaGait-v1", "DogzillaResidual-v0"]
    blocks = re.split(r"^(?=Dogzilla)", out.stdout, flags=re.M)[1:]
    assert [block.splitlines()[0] for block in blocks] == list(doc)
    for block, result in zip(blocks, doc.values()):
        wall = float(re.search(r"ratio env/raw\s+([0-9.]+)", block).group(1))
        cpu = float(re.search(r"ratio in CPU time\s+([0-9.]+)", block).group(1))
        # raw time / env time: the env does the raw loop's physics plus its own work, so
        # about 1 or below; far above 1 would mean the two sides did not do the same work.
        assert 0.0 < wall < 5.0 and 0.0 < cpu < 5.0, block
        assert wall == pytest.approx(result["ratio"], abs=5e-4)
        assert cpu == pytest.approx(result["cpu_ratio"], abs=5e-4)
        assert len(result["ratios"]) == 3 and result["final_qpos_gap"] < 1e-9
    # 50 ticks of 20 ms in 2 ms physics steps (dogzilla.xml's timestep) is 500 steps.
    assert doc["DogzillaResidual-v0"]["physics_steps"] == 500
    assert doc["DogzillaGait-v1"]["physics_steps"] >= 2 * 8 * 10  # 2 cycles of >= 8 ticks
