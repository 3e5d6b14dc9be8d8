"""``bench robustness``: the table's structure and its statistics, recomputed independently."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from dogzilla_gait.train.robustness import mean_ci
from tests.train.conftest import cli

WORLDS = ["flat", "uphill-pushes", "mixed-4"]


def _interval(values):
    """scipy's own t interval of the mean: (low, high)."""
    x = np.asarray(values, dtype=float)
    return stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))


def test_mean_ci_is_students_t_interval():
    values = [0.031, 0.047, 0.022]
    mean, half = mean_ci(values)
    low, high = _interval(values)
    assert mean == pytest.approx((low + high) / 2) and half == pytest.approx((high - low) / 2)
    # the textbook t(0.975, 2) = 4.303 (two degrees of freedom)
    assert half == pytest.approx(4.303 * np.std(values, ddof=1) / math.sqrt(3), rel=1e-4)
    assert mean_ci([0.5]) == (0.5, None)


def test_bench_robustness_short(tmp_path):
    out, table = tmp_path / "rob", tmp_path / "rob.json"
    proc = cli(
        "bench", "robustness", "--short", "--budget", "20", "--duration", "2",
        "--speeds", "0.1", "--json", str(table), "--out", str(out), "--no-progress",
        timeout=600,
    )  # fmt: skip
    doc = json.loads(table.read_text())
    assert doc["worlds"] == WORLDS and doc["seeds"] == 3 and doc["speeds_mps"] == [0.1]
    keys = [(r["key"], r["worlds"]) for r in doc["rows"]]
    assert keys == [
        (m, g) for m in ("residual", "cmaes", "ppo", "tg") for g in ("disturbed", "flat")
    ]
    for row in doc["rows"]:
        by_seed = doc["episodes"][row["key"]]
        assert len(by_seed) == (1 if row["key"] == "tg" else 3) == row["seeds"]
        per_seed = {"falls": [], "speed_err_mps": [], "max_tilt_deg": []}
        for episodes in by_seed.values():
            # every world at every speed, once
            assert sorted(e["world"] for e in episodes) == sorted(WORLDS)
            mine = [e for e in episodes if (e["world"] == "flat") == (row["worlds"] == "flat")]
            assert row["episodes_per_seed"] == len(mine) == (1 if row["worlds"] == "flat" else 2)
            per_seed["falls"].append(sum(e["fell"] for e in mine))
            per_seed["speed_err_mps"].append(np.mean([e["speed_err_mps"] for e in mine]))
            per_seed["max_tilt_deg"].append(np.mean([e["max_tilt_deg"] for e in mine]))
            for e in mine:  # a fall is a tilt past the env's 40 deg or the base down
                assert e["fell"] or e["max_tilt_deg"] <= 40.0
        for stat, values in per_seed.items():
            assert [row["per_seed"][s][stat] for s in by_seed] == pytest.approx(values)
            assert row[stat] == pytest.approx(np.mean(values))
            if len(values) < 2:
                assert row[f"{stat}_ci95"] is None
            elif np.std(values) == 0:
                assert row[f"{stat}_ci95"] == pytest.approx(0.0)
            else:
                low, high = _interval(values)
                assert row[f"{stat}_ci95"] == pytest.approx((high - low) / 2)
        if row["key"] != "tg":  # equal budget: each stops at the first step past it
            assert 20 <= row["sim_s"] <= 30
    # the printed table shows mean ± half-width as stored
    r0 = doc["rows"][0]
    assert f"{r0['speed_err_mps']:.3f} ± {r0['speed_err_mps_ci95']:.3f}" in proc.stdout
    assert doc["table"] in proc.stdout
    for sub in ("residual-0", "cmaes-2", "ppo-1"):
        assert (out / sub / "run.json").is_file()


def test_bench_robustness_refuses_too_few_seeds_without_a_folder(tmp_path):
    proc = cli(
        "bench", "robustness", "--seeds", "2", "--out", str(tmp_path / "x"), check=False
    )  # fmt: skip
    assert proc.returncode != 0 and "--seeds 3" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "x").exists()
