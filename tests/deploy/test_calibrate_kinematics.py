"""``calibrate --kinematics`` through the wire, ``fit``, and deploy with the calibration.

The emulated robot is a different one than the code assumes (``emulate --calibration
TRUTH.json``); nothing but the serial link tells the client about it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from conftest import REPO, THESIS_GAIT
from test_deploy_cli import blocked_env, run_cli, start_emulator, stop_process  # noqa: F401

from dogzilla_gait.deploy.calibration.kinematic_session import plan_kinematics
from dogzilla_gait.deploy.wire import registers
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.deploy.wire.frames import leg_limit_violations
from dogzilla_gait.emulator.pty_emulator import PtyEmulator
from dogzilla_gait.emulator.virtual_robot import KinematicBody, VirtualDogzilla, make_body
from dogzilla_gait.policies import kinematics as kin
from dogzilla_gait.policies.calibration import load_calibration

# A robot whose stance, read through the assumed mapping, is 30 mm off: deploy refuses it.
TRUTH = {
    "schema_version": 1,
    "kinematics": {
        "l1_mm": 33.0,
        "l2_mm": 58.0,
        "l3_mm": 80.0,
        "shoulder": {"servo_offset_deg": -2.0, "servo_sign": 1},
        "thigh": {"servo_offset_deg": 6.0, "servo_sign": -1},
        "calf": {"servo_offset_deg": 95.0, "servo_sign": -1},
    },
}
SMALL_GRID = ["--grid", "3", "2", "3", "--step", "6"]


@pytest.fixture
def truth_file(tmp_path):
    path = tmp_path / "TRUTH.json"
    path.write_text(json.dumps(TRUTH))
    return path


def test_plan_stays_inside_leg_limit_and_ramps_in_small_steps():
    plan = plan_kinematics(step_mm=3.0)
    samples = np.concatenate(plan.ramps_mm + [plan.back_mm])
    assert leg_limit_violations(samples) == []
    start = np.tile([0.0, 0.0, 105.0], (4, 1))
    path = np.concatenate([start[None], samples])
    assert np.linalg.norm(np.diff(path, axis=0), axis=-1).max() <= 3.0 + 1e-9
    np.testing.assert_allclose(path[-1], start)
    # Every joint moves: x, y and z each span most of LEG_LIMIT on every leg.
    span = plan.poses_mm.max(axis=0) - plan.poses_mm.min(axis=0)
    assert np.all(span > [45.0, 22.0, 25.0])


def test_dry_run_prints_the_plan_and_needs_no_port_nor_mujoco(blocked_env):  # noqa: F811
    result = subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", "calibrate", "--kinematics", "--dry-run"],
        capture_output=True, text=True, env=blocked_env, timeout=60, cwd=str(REPO),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "48 poses" in result.stdout and "nothing sent, port not opened" in result.stdout
    assert result.stdout.count("pose ") >= 48


def test_without_a_terminal_nor_yes_nothing_is_sent(tmp_path):
    with PtyEmulator() as emu:
        result = subprocess.run(
            [sys.executable, "-m", "dogzilla_gait", "calibrate", "--kinematics",
             "--port", emu.path, "--out", str(tmp_path / "run")],
            capture_output=True, text=True, timeout=60, cwd=str(REPO), stdin=subprocess.DEVNULL,
        )  # fmt: skip
        time.sleep(0.1)
        assert emu.received == []
    assert result.returncode == 2 and "lifted" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "run").exists()


def test_the_emulated_robot_applies_its_own_firmware_ik(truth_file):
    body = make_body("kinematic", load_calibration(truth_file))
    body.command_feet(np.tile([0.0, 0.0, 138.0 - 1e-9], (4, 1)), 0.0)
    # A foot L2 + L3 = 138 mm below the thigh joint hangs the leg straight: thigh joint
    # angle 0 = servo (6 - 0) / 1 = 6 deg, calf angle 0 = servo 95 deg, clipped to MOTOR_LIMIT
    # 57 deg; shoulder angle 0 = servo 2 deg.
    np.testing.assert_allclose(body.motor_angles_deg(0.0)[0], [2.0, 6.0, 57.0], atol=1e-3)


def test_stance_check_reads_the_feet_through_the_calibration(truth_file):
    from dogzilla_gait.deploy.replay.plan import measured_stance
    from dogzilla_gait.deploy.wire.firmware import stand_servo_deg
    from dogzilla_gait.errors import SafetyError

    truth = load_calibration(truth_file)
    servo = np.tile(stand_servo_deg(truth), (4, 1))  # what the hidden robot reports standing
    feet = measured_stance(servo, calibration=truth)
    # The vendor reset pose's feet on the assumed robot: 9.4 mm behind, 106.4 mm below.
    np.testing.assert_allclose(feet, np.tile([-9.38, 0.0, 106.37], (4, 1)), atol=0.01)
    with pytest.raises(SafetyError, match="30 mm from the stance") as err:
        measured_stance(servo)
    assert "calibrate --kinematics" in err.value.fix
    with pytest.raises(SafetyError) as err:  # a robot truly not standing, calibration given
        measured_stance(np.tile([0.0, 0.0, 0.0], (4, 1)), calibration=truth)
    assert "calibrate" not in err.value.fix


def test_ctrl_c_stops_and_stands_and_leaves_no_log(tmp_path):
    with PtyEmulator(VirtualDogzilla()) as emu:
        proc = subprocess.Popen(
            [sys.executable, "-m", "dogzilla_gait", "calibrate", "--kinematics", "--yes",
             "--port", emu.path, "--out", str(tmp_path / "run")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO),
        )  # fmt: skip
        assert "battery" in proc.stdout.readline() + proc.stdout.readline()
        assert proc.stdout.readline().startswith("pose 1/")
        code, _, err = stop_process(proc)
        time.sleep(0.1)
        writes = [r.frame for r in emu.writes()]
    assert code == 130, err
    # The last frames: stop (speeds zero, mark time off), then stand.
    assert [w.address for w in writes[-5:]] == [
        registers.VX,
        registers.VY,
        registers.MARK_TIME,
        registers.VYAW,
        registers.STAND,
    ]
    assert any(w.address == registers.LEG_POS for w in writes)
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_self_consistency_calibrate_fit_and_deploy_accept_the_robot(tmp_path, truth_file):
    proc, port = start_emulator("--lifted", "--calibration", str(truth_file))
    try:
        log = tmp_path / "session"
        result = run_cli(
            "calibrate", "--kinematics", "--port", port, "--out", str(log), "--yes", *SMALL_GRID
        )
        assert result.returncode == 0, result.stderr
        first = json.loads((log / "kinematics.jsonl").read_text().splitlines()[0])
        assert first["firmware"] == "EMU-0.1" and first["battery_pct"] == 80
        out = tmp_path / "calibration.json"
        out.write_text(json.dumps({"schema_version": 1, "servos": {"calf": {"kp": 5.0}}}))
        result = run_cli("fit", str(log), "--out", str(out))
        assert result.returncode == 0, result.stderr
        fitted = load_calibration(out)
        assert fitted.servos.calf.kp == 5.0  # the other section is kept
        k, t = fitted.kinematics, TRUTH["kinematics"]
        np.testing.assert_allclose(
            [k.l1_mm, k.l2_mm, k.l3_mm], [t["l1_mm"], t["l2_mm"], t["l3_mm"]], atol=1.0
        )
        for name in ("shoulder", "thigh", "calf"):
            zero = getattr(k, name)
            assert zero.servo_offset_deg == pytest.approx(t[name]["servo_offset_deg"], abs=0.5)
            assert zero.servo_sign == t[name]["servo_sign"]
        gait = [str(THESIS_GAIT), "--port", port, "--duration", "0.2", "--ramp", "0.1"]
        refused = run_cli("deploy", *gait)
        assert refused.returncode == 2
        assert "not standing as expected" in refused.stderr
        assert "servo mapping or leg geometry may differ" in refused.stderr
        assert "dogzilla-gait calibrate --kinematics" in refused.stderr
        accepted = run_cli("deploy", *gait, "--calibration", str(out))
        assert accepted.returncode == 0, accepted.stderr
        assert "standing: feet within" in accepted.stdout
    finally:
        code, _, err = stop_process(proc)
    assert code == 0, err


def test_deploy_refuses_a_calibration_that_cannot_stand_before_the_port(tmp_path):
    bad = tmp_path / "short.json"
    bad.write_text(json.dumps({"schema_version": 1, "kinematics": {"l2_mm": 40, "l3_mm": 50}}))
    result = run_cli(
        "deploy", str(THESIS_GAIT), "--port", "/dev/nonexistent", "--calibration", str(bad)
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "out of reach" in result.stderr and str(bad) in result.stderr
    assert "/dev/nonexistent" not in result.stderr


class DeafBody(KinematicBody):
    """A robot whose firmware ignores foot-position writes (its servos stay at the stand)."""

    def command_feet(self, feet_mm, t_s):
        pass


def test_fit_of_a_log_where_nothing_moved_writes_nothing(tmp_path):
    with PtyEmulator(VirtualDogzilla(DeafBody())) as emu:
        script = textwrap.dedent(
            f"""
            from dogzilla_gait import cli
            raise SystemExit(cli.main(["calibrate", "--kinematics", "--yes", "--port",
                {emu.path!r}, "--out", {str(tmp_path / "run")!r}, *{SMALL_GRID!r}]))
            """
        )
        result = subprocess.run(
            [sys.executable, "-c", script],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=str(REPO),
        )
    assert result.returncode == 0, result.stderr
    fit = run_cli("fit", str(tmp_path / "run"), "--out", str(tmp_path / "cal.json"))
    assert fit.returncode == 2 and "no leg moved" in fit.stderr and "Traceback" not in fit.stderr
    assert not (tmp_path / "cal.json").exists()


def test_emulate_sim_lifted_is_the_hidden_robot_on_a_stand(truth_file):
    feet = np.tile([10.0, 5.0, 100.0], (4, 1))
    proc, port = start_emulator("--sim", "--lifted", "--calibration", str(truth_file))
    try:
        with Dogzilla(port, handle_signals=False) as dog:
            dog.write_leg_positions(feet)
            time.sleep(1.0)
            servo = dog.read_motor_angles()
            imu = dog.read_imu()
    finally:
        code, _, err = stop_process(proc)
    assert code == 0, err
    # The hidden robot's own IK of that foot, not the assumed robot's (3+ degrees apart).
    truth = load_calibration(truth_file)
    g = truth.geometry
    hidden = kin.joint_to_servo(
        kin.joint_angles_all(kin.leg_frame_to_body(feet, None, g), geometry=g), truth
    )
    assumed = kin.joint_to_servo(kin.joint_angles_all(kin.leg_frame_to_body(feet)))
    np.testing.assert_allclose(servo, hidden, atol=1.0)
    assert np.abs(servo - assumed).max() > 3.0
    assert abs(imu.roll_deg) < 1.0 and abs(imu.pitch_deg) < 1.0  # held level in the air
