"""Steered deploys through the wire into the emulator's MuJoCo body (``emulate --pty --sim``).

The default tier's walks use the hand-made table of ``test_steer_schedule.py`` (gains 1,
loose bands); the acceptance walks use the table the search made, shipped as
``configs/gaits/steer.json``. A walk whose emulator skipped simulated time (a busy
machine) is not judged: it is walked again, and fails after WALK_TRIES.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from test_deploy_cli import run_cli, start_emulator, stop_process
from test_steer_schedule import write_table

pytest.importorskip("mujoco")

LINK_TIMEOUT_S = "0.2"  # a loaded machine's late replies are not what these tests are about
WALK_TRIES = 3
SEARCHED_TABLE = "configs/gaits/steer.json"


def steered_walk(tmp_path, deploy_args, emulator_args=(), table=None, source=None):
    """``emulate --pty --sim --sim-log`` and one steered deploy into it (of ``source``, the
    deploy arguments naming what walks, else ``table``, else the hand-made table), walked
    again while the emulator skipped simulated time; (deploy, sim log)."""
    for attempt in range(WALK_TRIES):
        result, summary = _walk_once(
            tmp_path / f"try-{attempt}", deploy_args, emulator_args, table, source
        )
        if summary["skipped_commanded_s"] == 0:
            return result, summary
    pytest.fail(f"the emulator skipped simulated time in {WALK_TRIES} walks: not judged")


def _walk_once(tmp_path, deploy_args, emulator_args, table, source):
    tmp_path.mkdir(parents=True, exist_ok=True)
    if source is None:
        table = write_table(tmp_path / "table.json") if table is None else table
        source = (str(table),)
    log = tmp_path / "sim.json"
    proc, path = start_emulator("--sim", "--sim-log", str(log), *emulator_args)
    try:
        result = run_cli(
            "deploy", *source, *deploy_args, "--port", path, "--ramp", "0.5",
            "--settle", "0.3", "--link-timeout", LINK_TIMEOUT_S,
        )  # fmt: skip
    finally:
        code, _, err = stop_process(proc)
    assert code == 0, err
    return result, json.loads(log.read_text())


def walked_yaw_deg(summary):
    """The base's yaw change over the run, unwrapped through the path rows, deg."""
    yaw = np.unwrap(np.radians([row[3] for row in summary["path"]]))
    return float(np.degrees(yaw[-1] - yaw[0]))


@pytest.mark.realtime
@pytest.mark.parametrize("sign", [1, -1])
def test_turning_in_place_turns_the_way_and_about_as_far_as_commanded(tmp_path, sign):
    result, summary = steered_walk(tmp_path, ("--yaw-rate", str(0.8 * sign), "--duration", "3"))
    assert result.returncode == 0, result.stderr
    assert "heading hold on" in result.stdout
    assert "the robot confirmed" in result.stdout
    # 0.8 rad/s for 3 s is 137.5 deg: 8 cycles of 0.4 s at 0.75 rad/s (the ramps mark time)
    assert (
        f"8 cycles of 0.4 s = 3.20 s at (vx 0 m/s, vy 0 m/s, wz {0.75 * sign:g} rad/s)"
        in result.stdout
    )
    commanded = np.degrees(0.8 * 3)
    turned = sign * walked_yaw_deg(summary)
    assert 0.8 * commanded < turned < 1.2 * commanded  # 136.6 and 139.2 deg measured
    # the path's last row and final_yaw_deg agree (modulo a turn)
    assert abs((sign * turned - summary["final_yaw_deg"] + 180) % 360 - 180) < 1.0
    assert summary["falls"] == 0 and summary["instabilities"] == 0
    # in place: the base stays within a few cm of where it started
    x, y, _ = summary["base_position_m"]
    assert np.hypot(x, y) < 0.1


@pytest.mark.realtime
def test_heading_hold_holds_the_yaw_the_wire_reports_even_when_it_drifts(tmp_path):
    """Marking time with a gyro that drifts 3 deg/s: the PI keeps the reported yaw where it
    began, so the body turns against the drift: the loop closes on the wire's reading."""
    result, summary = steered_walk(
        tmp_path, ("--yaw-rate", "0", "--duration", "6"), ("--imu-yaw-drift", "3")
    )
    assert result.returncode == 0, result.stderr
    line = next(x for x in result.stdout.splitlines() if x.startswith("yaw read"))
    first, last = (float(w) for w in line.split("from ")[1].split(" deg")[0].split(" to "))
    assert abs(last - first) < 5.0  # held (6 s of drift alone would be 18 deg)
    # the true heading went the other way: most of -3 deg/s over the 6 s of gait
    assert -25.0 < summary["final_yaw_deg"] < -9.0


@pytest.mark.slow
@pytest.mark.realtime
def test_heading_hold_keeps_a_straight_walk_on_uneven_feet_straighter(tmp_path):
    """2 m straight on feet of unequal friction: heading hold drifts less than none."""
    drift = {}
    for flag in ((), ("--no-heading-hold",)):
        result, summary = steered_walk(
            tmp_path / ("free" if flag else "held"),
            ("--vx", "0.1", "--duration", "20", *flag),
            ("--foot-friction", "0.5,1.0,0.5,1.0"),
        )
        assert result.returncode == 0, result.stderr
        drift[bool(flag)] = abs(walked_yaw_deg(summary))
    held, free = drift[False], drift[True]
    print(f"heading drift over 20 s at 0.1 m/s: held {held:.1f} deg, free {free:.1f} deg")
    assert drift[False] < drift[True]


# --- the acceptance walks, with the table the search made ------------------------------
@pytest.fixture
def searched_table():
    """The shipped steering table, or the one DOGZILLA_STEER_TABLE names."""
    return os.environ.get("DOGZILLA_STEER_TABLE", SEARCHED_TABLE)


def judged(result, summary):
    assert result.returncode == 0, result.stderr
    assert summary["falls"] == 0
    return summary


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.parametrize("wz", [0.5, 1.0])
def test_turning_in_place_is_within_15_percent(tmp_path, searched_table, wz):
    duration = 6.0
    result, summary = steered_walk(
        tmp_path, ("--yaw-rate", str(wz), "--duration", str(duration)), table=searched_table
    )
    judged(result, summary)
    print(f"turn {wz} rad/s x {duration} s: walked {walked_yaw_deg(summary):.1f} deg of "
          f"{math.degrees(wz * duration):.1f}")  # fmt: skip
    assert walked_yaw_deg(summary) == pytest.approx(math.degrees(wz * duration), rel=0.15)


@pytest.mark.slow
@pytest.mark.realtime
def test_side_stepping_is_within_15_percent(tmp_path, searched_table):
    result, summary = steered_walk(
        tmp_path, ("--vy", "0.1", "--duration", "6"), table=searched_table
    )
    judged(result, summary)
    print(f"side-step 0.1 m/s x 6 s: walked y {summary['base_position_m'][1]:.3f} m of 0.6")
    assert summary["base_position_m"][1] == pytest.approx(0.1 * 6, rel=0.15)


def square_ends(tmp_path, emulator_args=(), table=None, source=None):
    """The 1 m square (forward 1 m, turn 90 deg in place, four times) walked through the
    wire; (deploy, sim log, metres and degrees from the start)."""
    side = [{"vx": 0.2, "duration_s": 5.0}, {"yaw_rate": 0.75, "duration_s": math.pi / 2 / 0.75}]
    path = tmp_path / "square.json"
    tmp_path.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(side * 4))
    result, summary = steered_walk(
        tmp_path, ("--path", str(path)), emulator_args, table=table, source=source
    )
    x, y, _ = summary["base_position_m"]
    yaw_miss = abs((walked_yaw_deg(summary) - 360 + 180) % 360 - 180)
    return result, summary, math.hypot(x, y), yaw_miss


@pytest.mark.slow
@pytest.mark.realtime
def test_a_one_metre_square_ends_near_where_it_started(tmp_path, searched_table):
    result, summary, ends_m, yaw_miss = square_ends(tmp_path, table=searched_table)
    judged(result, summary)
    print(f"1 m square: ends {ends_m:.3f} m and {yaw_miss:.1f} deg from its start")
    assert ends_m < 0.15
    assert yaw_miss < 15


@pytest.mark.slow
@pytest.mark.realtime
def test_heading_hold_keeps_2_m_straight_within_5_degrees(tmp_path, searched_table):
    drift = {}
    for flag in ((), ("--no-heading-hold",)):
        result, summary = steered_walk(
            tmp_path / ("free" if flag else "held"),
            ("--vx", "0.2", "--duration", "10", *flag),
            ("--foot-friction", "0.5,1.0,0.5,1.0"),
            table=searched_table,
        )
        drift[bool(flag)] = abs(walked_yaw_deg(judged(result, summary)))
    print(f"2 m straight, uneven feet: drift {drift[False]:.1f} deg held, {drift[True]:.1f} free")
    assert drift[False] <= 5.0 < drift[True]
