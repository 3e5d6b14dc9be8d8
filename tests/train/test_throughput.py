"""``bench train-throughput --short``: both envs, both sides measured, the JSON whole."""

from __future__ import annotations

import json

import pytest

from tests.train.conftest import cli


def test_train_throughput_measures_both_envs_and_writes_their_ratios(tmp_path):
    out = tmp_path / "throughput.json"
    proc = cli("bench", "train-throughput", "--short", "--json", str(out), timeout=300)
    doc = json.loads(out.read_text())
    r = doc["results"]
    assert doc["bench"] == "train-throughput" and doc["total"] == 2
    assert doc["git"] and doc["machine"] and doc["date"]
    assert set(r["envs"]) == {"DogzillaGait-v1", "DogzillaCommand-v0"}
    gait, command = r["envs"]["DogzillaGait-v1"], r["envs"]["DogzillaCommand-v0"]
    # the top level keeps the per-cycle env's numbers
    assert r["config"] == "configs/quickstart.yaml" and r["ratio"] == gait["ratio"]
    assert command["config"] == "configs/commands.yaml"
    for e in (gait, command):
        assert e["bare_workers"] == 2 and e["n_envs"] >= 2 and e["vec_env"] == "workers"
        assert e["bare_before_steps_per_s"] > 0 and e["bare_after_steps_per_s"] > 0
        mean = (e["bare_before_steps_per_s"] + e["bare_after_steps_per_s"]) / 2
        assert e["ratio"] == pytest.approx(e["ppo_steps_per_s"] / mean)
        assert f"{e['ratio']:.3f}" in proc.stdout
        # PPO collects whole rollouts: --short asks for 256 env steps in rollouts of 128
        # steps per env, so one rollout per env (more only if the config has more envs)
        assert e["ppo_env_steps"] == max(256, 128 * e["n_envs"])
    assert doc["passed"] == sum(int(e["ratio"] >= 0.8) for e in (gait, command))
    # the quickstart's worlds are the plane; commands.yaml asks for rough floors in half
    assert gait["bare_worlds"] == 8 and gait["bare_rough_worlds"] == 0
    assert command["bare_worlds"] == 8 and command["bare_rough_worlds"] == 4
    # a per-cycle step is a whole gait cycle of 0.16-8 s at the model's 2 ms step; a
    # command step is a half cycle of 0.15 s (75 steps), plus 0.3 s of settling per episode
    n = gait["ppo_env_steps"]
    assert n * 80 <= gait["ppo_physics_steps"] <= n * 4000
    n = command["ppo_env_steps"]
    assert n * 75 <= command["ppo_physics_steps"] <= n * (75 + 150)
