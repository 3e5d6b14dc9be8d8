"""``bench sim2real --short``: the whole pipeline through the wire on one drawn robot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
    assert speed["walked_runs_mps"] == [pytest.approx(sim["mean_speed_mps"])]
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


def test_a_row_walked_three_times_is_their_mean_and_the_first_log_is_compared(
    tmp_path, monkeypatch
):
    from dogzilla_gait.bench_robot import sim2real

    speeds = iter([0.06, 0.09, 0.03])  # the emulator's tape measure of each walk
    stems, compared = [], []

    def walk_once(robot, gait, calibration, speed, plan, stem):
        stems.append(stem.name)
        v = next(speeds)
        return {"mean_speed_mps": v, "commanded_distance_x_m": v * 8.0, "falls": int(v < 0.05)}

    def cli(*args, timeout=0):
        log, out = args[1], args[args.index("--out") + 1]
        compared.append((log, args[args.index("--distance-m") + 1]))
        (tmp_path / out).mkdir(parents=True)
        model = 0.08 if "--calibration" in args else 0.05
        doc = {"speed": {"model_speed_mps": model}, "joints": {"all": {"rmse_deg": 1.0}}}
        (tmp_path / out / "compare.json").write_text(json.dumps(doc))
        return ""

    monkeypatch.setattr(sim2real, "walk_once", walk_once)
    monkeypatch.setattr(sim2real, "cli", cli)
    plan = sim2real.Plan.full()
    row = sim2real.walk("random:1", tmp_path / "g.json", tmp_path / "c.json", 0.2, plan, tmp_path)
    assert plan.walks == 3 and stems == ["walk-0.20", "walk-0.20-2", "walk-0.20-3"]
    assert row["walked_runs_mps"] == [0.06, 0.09, 0.03]
    assert row["walked_mps"] == pytest.approx(0.06) and row["falls"] == 1
    # both models replay the first walk's log with its own distance
    assert compared == [(str(tmp_path / "walk-0.20.jsonl"), "0.480000")] * 2
    assert row["predicted_fitted_mps"] == 0.08 and row["predicted_nominal_mps"] == 0.05
    assert row["stream_error_fitted_mrad"] == pytest.approx(17.453, abs=1e-3)


def test_every_drawn_field_is_in_exactly_one_physics_group():
    from dogzilla_gait.bench_robot.sim2real import PHYSICS_GROUPS
    from dogzilla_gait.bench_robot.spec import RANGES

    fields = [f for group in PHYSICS_GROUPS.values() for f in group]
    assert sorted(fields) == sorted(RANGES)


def test_a_variant_sets_its_group_to_the_defaults_and_keeps_the_rest_drawn():
    from dogzilla_gait.bench_robot.sim2real import variant_spec
    from dogzilla_gait.bench_robot.spec import BenchSpec, draw_spec, spec_from_mapping

    drawn, default = draw_spec(1007).to_json(), BenchSpec(seed=1007).to_json()
    supply = variant_spec(1007, "supply")
    assert supply["supply_v"] == 7.4 and supply["sag_ohm"] == 0.15
    assert {k for k in drawn if supply[k] != drawn[k]} == {"supply_v", "sag_ohm"}
    zeros = variant_spec(1007, "zeros")
    assert (
        zeros["zero_offset_deg"] == [0.0] * 12 and zeros["kp_nm_per_rad"] == drawn["kp_nm_per_rad"]
    )
    assert variant_spec(1007, "all") == default
    read = spec_from_mapping(zeros)  # what emulate --robot makes of the variant's file
    assert read.zero_offset_deg == (0.0,) * 12
    assert read.kp_nm_per_rad == draw_spec(1007).kp_nm_per_rad


def test_the_ablation_walks_every_row_on_every_variant(tmp_path, monkeypatch):
    from dogzilla_gait.bench_robot import sim2real
    from dogzilla_gait.bench_robot.spec import load_spec

    walked = []

    def walk_once(robot, gait, calibration, speed, plan, stem):
        spec = load_spec(robot)  # the variant the emulator is handed, read as it reads it
        walked.append((stem.name, spec.sag_ohm))
        return {"mean_speed_mps": speed / 2, "falls": int(speed > 0.2)}

    monkeypatch.setattr(sim2real, "walk_once", walk_once)
    out = sim2real.ablate(1007, tmp_path / "g.json", tmp_path / "c.json", sim2real.Plan.full(),
                          tmp_path)  # fmt: skip
    assert list(out) == [*sim2real.PHYSICS_GROUPS, "all"]
    assert len(walked) == 8 * 3 and walked[0][0] == "ablate-zeros-0.10"
    assert dict(walked)["ablate-supply-0.20"] == 0.15  # the default sag, not the drawn one
    assert out["supply"][2] == {"target_mps": 0.25, "walked_mps": 0.125, "falls": 1}
    lines = sim2real.ablation_lines([{"seed": 1007, "ablation": out, "speeds": [
        {"target_mps": v, "walked_mps": 0.05} for v in (0.10, 0.20, 0.25)]}])  # fmt: skip
    assert lines[0] == "| robot | set to the defaults | at 0.10 | at 0.20 | at 0.25 |"
    assert "| 1007 | supply | 0.050 | 0.100 | 0.125 F |" in lines


def test_a_walk_that_fell_behind_real_time_is_walked_again_then_fails(tmp_path, monkeypatch):
    import contextlib

    from dogzilla_gait.bench_robot import sim2real
    from dogzilla_gait.errors import ArtifactError

    skipped = []  # what each emulator run writes as its skipped time

    @contextlib.contextmanager
    def emulator(robot, flag, sim_log):
        assert not Path(sim_log).exists()  # the emulator refuses to overwrite a sim log
        yield "/dev/null"
        Path(sim_log).write_text(json.dumps({"skipped_commanded_s": skipped.pop(0)}))

    monkeypatch.setattr(sim2real, "emulator", emulator)
    monkeypatch.setattr(sim2real, "cli", lambda *args: "")
    plan, stem = sim2real.Plan.short(), tmp_path / "walk-0.10"
    skipped[:] = [0.01, 0.0]
    assert sim2real.walk_once("random:0", stem, stem, 0.1, plan, stem) == {
        "skipped_commanded_s": 0.0
    }
    skipped[:] = [0.01, 0.02, 0.0]
    stem = tmp_path / "walk-0.20"
    with pytest.raises(ArtifactError, match=r"skipped 0\.02 s .* in each of 2 attempts"):
        sim2real.walk_once("random:0", stem, stem, 0.2, plan, stem)
    assert skipped == [0.0]  # two attempts, no third
    # the walks that fell behind are kept aside, the judged one under the stem
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "walk-0.10-behind-1.sim.json", "walk-0.10.sim.json",
        "walk-0.20-behind-1.sim.json", "walk-0.20-behind-2.sim.json",
    ]  # fmt: skip
