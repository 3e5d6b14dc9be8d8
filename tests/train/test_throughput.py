"""``bench train-throughput`` at a tiny budget: both sides measured, the JSON whole."""

from __future__ import annotations

import json

import pytest

from tests.train.conftest import cli


def test_train_throughput_measures_both_sides_and_writes_their_ratio(tmp_path):
    out = tmp_path / "throughput.json"
    proc = cli("bench", "train-throughput", "--timesteps", "256", "--bare-s", "1",
               "--json", str(out), timeout=300)  # fmt: skip
    doc = json.loads(out.read_text())
    r = doc["results"]
    assert doc["bench"] == "train-throughput" and doc["total"] == 1
    assert doc["git"] and doc["machine"] and doc["date"]
    assert r["bare_workers"] == 2 and r["n_envs"] == 2 and r["vec_env"] == "subproc"
    assert r["bare_before_steps_per_s"] > 0 and r["bare_after_steps_per_s"] > 0
    # PPO collects whole rollouts (256 steps per env): 512 env steps, each a whole gait
    # cycle of 0.16-8 s at the model's 2 ms step (quickstart's action box)
    assert r["ppo_env_steps"] == 512
    assert 512 * 80 <= r["ppo_physics_steps"] <= 512 * 4000
    mean = (r["bare_before_steps_per_s"] + r["bare_after_steps_per_s"]) / 2
    assert r["ratio"] == pytest.approx(r["ppo_steps_per_s"] / mean)
    assert f"{r['ratio']:.3f}" in proc.stdout
