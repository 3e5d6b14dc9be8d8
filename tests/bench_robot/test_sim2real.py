"""``bench sim2real --short``: the whole pipeline through the wire on one drawn robot."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

ROBOT_KEYS = {"seed", "rmse_nominal_rad", "rmse_fitted_rad", "stream_error_mrad", "speeds"}
SPEED_KEYS = {"target_mps", "predicted_nominal_mps", "predicted_fitted_mps", "walked_mps"}


@pytest.mark.realtime
def test_the_short_bench_runs_every_step_and_its_json_is_whole(tmp_path):
    out, work = tmp_path / "sim2real.json", tmp_path / "work"
    result = subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", "bench", "sim2real", "--robots", "1",
         "--seed", "1000", "--short", "--json", str(out), "--work", str(work)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    doc = json.loads(out.read_text())
    assert doc["bench"] == "sim2real" and doc["total"] == 1 and doc["git"] and doc["machine"]
    (robot,) = doc["robots"]
    assert ROBOT_KEYS <= set(robot) and robot["seed"] == 1000
    (speed,) = robot["speeds"]
    assert SPEED_KEYS <= set(speed) and speed["target_mps"] == 0.10
    # the walked speed is the emulator's own tape measure, not a model's
    sim = json.loads((work / "robot-1000" / "walk-0.10.sim.json").read_text())
    assert speed["walked_mps"] == pytest.approx(sim["mean_speed_mps"])
    assert sim["robot"]["seed"] == 1000 and sim["skipped_commanded_s"] == 0
    # every session and fit left its files: the calibration has both sections
    calibration = json.loads((work / "robot-1000" / "calibration.json").read_text())
    assert {"kinematics", "servos"} <= set(calibration)
    assert robot["rmse_fitted_rad"] == calibration["servos"]["fit"]["rmse_after_rad"]
    assert "| 1000 |" in result.stdout and "robots meet the goal" in result.stdout


def test_a_bad_robot_count_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "s.json"
    result = subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", "bench", "sim2real", "--robots", "0",
         "--json", str(out)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert "--robots 0" in result.stderr and not out.exists()
