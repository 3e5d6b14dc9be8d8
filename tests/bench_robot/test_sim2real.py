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


def test_the_kinematics_error_is_the_worst_length_and_the_worst_servo_zero():
    from dogzilla_gait.bench_robot.sim2real import kinematics_error
    from dogzilla_gait.bench_robot.spec import BenchSpec

    zeros = (0.5, -1.0, 2.0) * 3 + (0.5, -1.0, -2.5)  # RR's calf 2.5 deg the other way
    truth = BenchSpec(l1_m=0.0310, l2_m=0.0610, l3_m=0.0745, zero_offset_deg=zeros)
    fitted = {
        "l1_mm": 31.3, "l2_mm": 60.6, "l3_mm": 74.0,  # errors 0.3, 0.4, 0.5 mm
        "shoulder": {"servo_offset_deg": 0.5}, "thigh": {"servo_offset_deg": -1.0},
        "calf": {"servo_offset_deg": 92.0},  # nominal 90: moved by 2.0
    }  # fmt: skip
    mm, deg = kinematics_error(fitted, truth)
    assert mm == pytest.approx(0.5) and deg == pytest.approx(4.5)


def test_the_goal_is_a_3x_cut_or_the_byte_floor_and_speeds_within_10_percent():
    from dogzilla_gait.bench_robot.sim2real import passes

    row = {"target_mps": 0.1, "predicted_fitted_mps": 0.10, "walked_mps": 0.095}
    robot = {"rmse_nominal_rad": 0.030, "rmse_fitted_rad": 0.009, "stream_error_mrad": 15.0,
             "speeds": [row]}  # fmt: skip
    assert passes(robot)
    assert not passes(dict(robot, speeds=[dict(row, walked_mps=0.085)]))
    assert not passes(dict(robot, stream_error_mrad=21.0))
    # near nominal: 12 mrad from 14 is no 3x cut, but within 1.5 byte steps (12.7 mrad)
    assert passes(dict(robot, rmse_nominal_rad=0.014, rmse_fitted_rad=0.012))
    assert not passes(dict(robot, rmse_nominal_rad=0.060, rmse_fitted_rad=0.021))
