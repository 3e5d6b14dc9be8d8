"""``bench policy`` of a command policy: recorded observations of its own env, the numpy
actor against torch on them, and the cost of one whole decision on the robot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dogzilla_gait.policies import command_obs
from dogzilla_gait.train.policy_bench import command_readings
from tests.envs.test_command_env import TINY
from tests.train.conftest import REPO, cli

pytest.importorskip("mujoco")


def test_the_readings_rebuild_the_observation():
    rng = np.random.default_rng(0)
    obs = rng.uniform(-0.9, 0.9, size=(50, 19)).astype(np.float32)
    obs[:, 7], obs[:, 8] = np.sin(2 * np.pi * obs[:, 0]), np.cos(2 * np.pi * obs[:, 0])
    for row in obs:
        np.testing.assert_allclose(
            command_obs.command_observation(*command_readings(row)), row, atol=1e-5
        )


def test_bench_policy_times_a_command_decision(tmp_path):
    run = tmp_path / "commands"
    args = ["train", "--config", str(REPO / "configs/commands.yaml"), "--out", str(run)]
    for item in TINY:
        args += ["--set", item]
    cli(*args, "--no-progress")
    out = tmp_path / "bench.json"
    proc = cli("bench", "policy", str(run), "--calls", "200", "--rounds", "2", "--json", str(out))
    assert "one decision (obs + actor + half_cycle_gait)" in proc.stdout
    result = json.loads(out.read_text())
    assert result["max_abs_action_diff"] <= 1e-5  # on observations its env recorded
    assert 0 < result["numpy_median_s"] <= result["decision_median_s"]
