"""The bench robot over the wire: ``emulate --pty --sim --robot random:SEED``, driven by deploy's
driver as a robot would be."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

# The deploy tests' subprocess helpers, imported as those tests import them.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from test_deploy_cli import deploy_into_emulator, start_emulator, stop_process  # noqa: E402

from dogzilla_gait.bench_robot.spec import draw_spec  # noqa: E402
from dogzilla_gait.deploy.wire.driver import Dogzilla  # noqa: E402
from dogzilla_gait.policies.kinematics import joint_angles_all, joint_to_servo, leg_frame_to_body  # noqa: E402

SEED = 4
WALKING = dict(xs_mm=-20.0, xg_mm=20.0, zm_mm=15.0, beta=0.75, period_s=0.75)
PERIOD_S = 0.034
FEET_MM = [
    np.tile([0.0, 0.0, 105.0], (4, 1)),
    np.tile([10.0, 0.0, 100.0], (4, 1)),
    np.tile([-10.0, 0.0, 110.0], (4, 1)),
    np.tile([0.0, 0.0, 105.0], (4, 1)),
]


def nominal_servo_deg(feet_mm: np.ndarray) -> np.ndarray:
    """What a client that assumes the nominal robot expects the servos to read."""
    return joint_to_servo(joint_angles_all(leg_frame_to_body(feet_mm)))


@pytest.mark.realtime
def test_stand_and_foot_commands_move_the_bench_robot_over_the_wire(tmp_path):
    log = tmp_path / "sim.json"
    proc, port = start_emulator("--sim", "--robot", f"random:{SEED}", "--sim-log", str(log))
    readings = []
    try:
        with Dogzilla(port, handle_signals=False) as dog:
            dog.stand()
            time.sleep(0.5)
            for feet in FEET_MM:
                dog.write_leg_positions(feet)
                time.sleep(0.4)
                readings.append(dog.read_motor_angles())
            roll, pitch, _ = dog.read_imu()
    finally:
        code, out, err = stop_process(proc)
    assert code == 0, err
    assert "sim: walked" in out and "Traceback" not in err
    summary = json.loads(log.read_text())
    assert summary["robot"] == draw_spec(SEED).to_json()  # this robot, not the nominal one
    assert summary["commands"]["feet"] == len(FEET_MM) and summary["commands"]["stand"] >= 1
    assert summary["falls"] == 0 and summary["instabilities"] == 0
    assert summary["skipped_commanded_s"] < 0.1  # a loaded machine's stall at most
    assert abs(roll) < 5 and abs(pitch) < 5
    # The servos went where the commands sent them, give or take what a nominal client
    # cannot know: hidden geometry, zero offsets, deadband, backlash (a few degrees).
    for feet, read in zip(FEET_MM, readings):
        assert np.abs(read - nominal_servo_deg(feet)).max() < 6.0
    # The calf servos follow the foot from (10, 100) to (-10, 110) mm: 5.6 -> 19.3 deg on
    # the nominal robot.
    assert np.all(readings[2][:, 2] - readings[1][:, 2] > 8.0)
    path = np.array(summary["path"])
    assert len(path) >= 10 * path[-1, 0]


@pytest.mark.realtime
def test_deploy_replays_a_gait_into_the_bench_robot(tmp_path):
    doc = json.loads(
        (Path(__file__).resolve().parents[2] / "configs/gaits/thesis.json").read_text()
    )
    doc.update(WALKING)
    gait = tmp_path / "walk.json"
    gait.write_text(json.dumps(doc))
    log = tmp_path / "sim.json"
    result, code, out, err = deploy_into_emulator(
        ("--sim", "--robot", f"random:{SEED}", "--sim-log", str(log)), gait
    )
    assert result.returncode == 0, result.stderr
    assert code == 0 and "Traceback" not in err
    summary = json.loads(log.read_text())
    # 2 cycles of 0.75 s and two 0.5 s ramps, one foot frame per sample period
    assert summary["commands"]["feet"] == round(2 * 0.75 / PERIOD_S) + 2 * round(0.5 / PERIOD_S)
    assert summary["falls"] == 0 and summary["instabilities"] == 0
    assert summary["max_tilt_deg"] < 20
