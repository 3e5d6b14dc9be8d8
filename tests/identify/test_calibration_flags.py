"""``--calibration F`` on train, search and evaluate: the model of this robot, named by its hash.

The calibration is the hidden robot of the servo tests (kp x0.7, kv x1.3, delay 65 ms
against the nominal 40 ms, deadband 0.01 rad).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.envs.randomization import SimOptions
from dogzilla_gait.policies.gait_file import load_gait_file, model_hash
from tests.train.conftest import REPO, TINY_SEARCH, TINY_TRAIN, cli, write_yaml

HIDDEN = {"kp": 3.913, "kv": 0.0468, "delay_s": 0.065, "deadband_rad": 0.01}
TRUTH = {"schema_version": 1, "servos": {k: dict(HIDDEN) for k in ("shoulder", "thigh", "calf")}}
NOMINAL_KP, NOMINAL_KV, NOMINAL_DELAY_S = 5.59, 0.036, 0.040  # dogzilla.xml, the env's 40 ms


@pytest.fixture
def truth(tmp_path):
    path = tmp_path / "TRUTH.json"
    path.write_text(json.dumps(TRUTH))
    return path


def _draws(env, n=12):
    draws = []
    for seed in range(n):
        env.reset(seed=seed)
        draws.append(env.episode_randomization)
    return draws


def test_randomised_worlds_are_centred_on_the_calibration(truth):
    options = SimOptions()
    envs = {"nominal": DogzillaGaitEnv(randomize=True), "truth": DogzillaGaitEnv(
        randomize=True, calibration=str(truth))}  # fmt: skip
    try:
        draws = {name: _draws(env) for name, env in envs.items()}
    finally:
        for env in envs.values():
            env.close()
    for name, kp0, kv0, shift in (
        ("nominal", NOMINAL_KP, NOMINAL_KV, 0.0),
        ("truth", HIDDEN["kp"], HIDDEN["kv"], HIDDEN["delay_s"] - NOMINAL_DELAY_S),
    ):
        kp = np.array([d["kp"] for d in draws[name]])
        kv = np.array([d["kv"] for d in draws[name]])
        latency = np.array([d["latency_s"] for d in draws[name]])
        lo, hi = options.kp_scale_range
        assert kp.min() >= kp0 * lo - 1e-9 and kp.max() <= kp0 * hi + 1e-9
        lo, hi = options.kv_scale_range
        assert kv.min() >= kv0 * lo - 1e-12 and kv.max() <= kv0 * hi + 1e-12
        lo, hi = options.latency_range_s
        assert latency.min() >= lo + shift - 1e-9 and latency.max() <= hi + shift + 1e-9
    # the calibrated draws sit around the calibrated gains: their mean is 0.7 of the nominal
    ratio = np.mean([d["kp"] for d in draws["truth"]]) / np.mean(
        [d["kp"] for d in draws["nominal"]]
    )
    assert ratio == pytest.approx(HIDDEN["kp"] / NOMINAL_KP, rel=0.05)


def test_search_with_a_calibration_writes_a_gait_that_names_that_robot(tmp_path, truth):
    config = write_yaml(tmp_path / "tiny_search.yaml", TINY_SEARCH)
    out = tmp_path / "out"
    cli("search", "--config", str(config), "--out", str(out), "--trials", "2",
        "--calibration", str(truth), "--no-progress")  # fmt: skip
    gait = load_gait_file(out / "best_gait.json")
    tuned = model_hash(calibration=str(truth))
    assert gait.model_hash == tuned != model_hash()
    assert gait.metadata["calibration"] == str(truth.resolve())
    record = json.loads((out / "run.json").read_text())
    assert record["model_hash"] == tuned and record["calibration"] == str(truth.resolve())
    assert f"calibration: {truth.resolve()}" in (out / "config.yaml").read_text()
    # deploy says which robot the gait was tuned for, and takes it with that calibration
    common = ["deploy", str(out / "best_gait.json"), "--dry-run", "--duration", "0.5"]
    refused = cli(*common, check=False)
    assert refused.returncode != 0
    assert f"tuned on model {tuned} (calibration {truth.resolve()})" in refused.stderr
    cli(*common, "--calibration", str(truth))


def test_train_with_a_calibration_trains_on_it(tmp_path, truth):
    config = write_yaml(tmp_path / "tiny_train.yaml", TINY_TRAIN)
    out = tmp_path / "run"
    cli("train", "--config", str(config), "--out", str(out), "--calibration", str(truth),
        "--no-progress")  # fmt: skip
    tuned = model_hash(calibration=str(truth))
    assert json.loads((out / "run.json").read_text())["model_hash"] == tuned
    assert load_gait_file(out / "best_gait.json").model_hash == tuned
    again = cli("train", "--resume", str(out), "--calibration", str(truth), check=False)
    assert again.returncode != 0 and "keeps the model it started on" in again.stderr


def test_evaluate_on_a_calibration_names_the_model_it_ran_on(tmp_path, truth):
    thesis = REPO / "configs" / "gaits" / "thesis.json"
    report = tmp_path / "eval.json"
    cli("evaluate", "--gait", str(thesis), "--cycles", "2", "--target-speed", "0.1",
        "--calibration", str(truth), "--json", str(report))  # fmt: skip
    doc = json.loads(report.read_text())
    assert doc["evaluated_model_hash"] == model_hash(calibration=str(truth)) != model_hash()
    assert doc["calibration"] == str(truth)


def test_a_bad_calibration_is_one_line_before_any_folder(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema_version": 1, "servos": {"shoulder": {"kp": -1.0}}}))
    config = write_yaml(tmp_path / "tiny_search.yaml", TINY_SEARCH)
    out = tmp_path / "out"
    result = cli("search", "--config", str(config), "--out", str(out), "--calibration", str(bad),
                 check=False)  # fmt: skip
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert "kp" in result.stderr and not out.exists()
