"""``bench optimizers`` at a tiny budget: every method runs, is scored the same way."""

from __future__ import annotations

import json

import pytest

from tests.train.conftest import cli


def test_bench_optimizers_smoke(tmp_path):
    out, table = tmp_path / "bench", tmp_path / "bench.json"
    proc = cli(
        "bench", "optimizers", "--budget", "12", "--episodes", "1", "--json", str(table),
        "--out", str(out), "--no-progress", timeout=300,
    )  # fmt: skip
    doc = json.loads(table.read_text())
    methods = [r["method"] for r in doc["rows"]]
    assert methods == ["thesis gait", "PPO policy", "PPO gait file", "CMA-ES", "random search"]
    assert doc["speeds_mps"] == [0.05, 0.10, 0.15, 0.20]
    for r in doc["rows"]:
        assert set(r["rms_err_mps"]) == {"0.05", "0.10", "0.15", "0.20"}
        assert [m["target_speed_mps"] for m in r["per_speed"]] == [0.05, 0.10, 0.15, 0.20]
        assert all(m["episodes"] == 1 and m["cycles"] <= 10 for m in r["per_speed"])
    by = {r["method"]: r for r in doc["rows"]}
    assert by["thesis gait"]["sim_s"] == 0.0
    # PPO stops at the first step past the budget: 2 envs x (0.6 s cycle + 0.3 s reset)
    assert 12 <= by["PPO policy"]["sim_s"] <= 12 + 2 * 0.9
    for name in ("CMA-ES", "random search"):  # 4 studies of 3 s, one 2.7 s trial past each
        assert 12 <= by[name]["sim_s"] <= 12 + 4 * 2.7
    # the thesis gait at 0.10 m/s walks ~0.02 m/s (rms error ~0.08), the number
    assert by["thesis gait"]["rms_err_mps"]["0.10"] == pytest.approx(0.08, abs=0.01)
    assert "thesis gait" in proc.stdout and "CMA-ES" in proc.stdout
    for sub in ("ppo", "cmaes", "random"):
        assert (out / sub / "best_gait.json").is_file()


def test_bench_randomize_scores_in_randomised_worlds(tmp_path):
    def baseline(*extra):
        table = tmp_path / f"b{len(extra)}.json"
        cli(
            "bench", "optimizers", "--methods", "baseline", "--budget", "1", "--episodes", "2",
            "--json", str(table), "--out", str(tmp_path / f"o{len(extra)}"), "--no-progress",
            *extra, timeout=300,
        )  # fmt: skip
        return json.loads(table.read_text())

    nominal, randomised = baseline(), baseline("--randomize")
    assert nominal["randomize"] is False and randomised["randomize"] is True
    worlds = [r["per_speed"][0] for r in (nominal["rows"][0], randomised["rows"][0])]
    # the same gait on the same seeds meets other worlds: tilt and margin move
    assert worlds[0]["max_tilt_deg"] != pytest.approx(worlds[1]["max_tilt_deg"], abs=1e-6)
    assert worlds[0]["stability_margin_mean_m"] != pytest.approx(
        worlds[1]["stability_margin_mean_m"], abs=1e-9
    )
