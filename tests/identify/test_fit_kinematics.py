"""Kinematic fits on (foot command, read-back) pairs, and bad logs.

The truths are never shown to the fit, and the pairs go through the vendor byte maps
(foot command bytes in, servo angle bytes out) like the wire; but the robot's firmware
IK that makes them is the project's own, the one the fit inverts. Recovering those
truths checks the fit's self-consistency, not that it identifies a robot whose firmware
differs. The recoveries from plain pairs are in the slow tier; the MuJoCo one stays, for
its refusal of pairs read from a robot standing on its legs.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dogzilla_gait.deploy.calibration.kinematic_session import plan_kinematics
from dogzilla_gait.deploy.wire import bytemaps
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.identify.kinematics import (
    KinematicPairs,
    fit_kinematics,
    load_kinematic_logs,
    servo_bytes_from_deg,
    simulate_pairs,
)
from dogzilla_gait.policies.calibration_data import Calibration, Kinematics, ServoZero

TOL_MM, TOL_DEG = 1.0, 0.5


def truth(l1, l2, l3, shoulder=(0.0, 1), thigh=(0.0, -1), calf=(90.0, -1)):
    return Kinematics(l1, l2, l3, ServoZero(*shoulder), ServoZero(*thigh), ServoZero(*calf))


TRUTHS = [
    truth(31.6, 60.0, 75.0),  # the assumed robot itself
    truth(31.6, 60.0, 80.0, thigh=(6.0, -1)),
    truth(33.0, 58.0, 80.0, shoulder=(-2.0, 1), thigh=(6.0, -1), calf=(95.0, -1)),
    truth(49.3, 60.0, 84.6),  # the vendor CAD's thigh-joint offset and calf
    truth(28.0, 64.0, 70.0, shoulder=(3.0, 1), thigh=(-5.0, -1), calf=(84.0, -1)),
    truth(31.6, 60.0, 75.0, shoulder=(1.5, -1)),  # shoulder servo mounted the other way
    truth(31.6, 60.0, 75.0, thigh=(-30.0, 1)),  # thigh servo the other way, zero moved
    truth(31.6, 60.0, 75.0, calf=(90.0, 1)),  # calf servo the other way
]


@pytest.mark.slow
@pytest.mark.parametrize("hidden", TRUTHS, ids=lambda k: f"L{k.l1_mm:g}-{k.l2_mm:g}-{k.l3_mm:g}")
def test_self_consistency_fit_recovers_a_truth_its_own_ik_made(hidden):
    plan = plan_kinematics()
    fit = fit_kinematics(simulate_pairs(hidden, plan.poses_mm))
    k = fit.kinematics
    np.testing.assert_allclose(
        [k.l1_mm, k.l2_mm, k.l3_mm], [hidden.l1_mm, hidden.l2_mm, hidden.l3_mm], atol=TOL_MM
    )
    np.testing.assert_allclose(k.servo_offset_deg, hidden.servo_offset_deg, atol=TOL_DEG)
    np.testing.assert_array_equal(k.servo_sign, hidden.servo_sign)
    # The residual is the byte rounding: about step/sqrt(12), 0.29 steps.
    assert 0.15 < fit.rms_steps < 0.45
    # The spread is honest: every error within 4 of its standard deviations.
    fitted = [k.l1_mm, k.l2_mm, k.l3_mm, *k.servo_offset_deg]
    true = [hidden.l1_mm, hidden.l2_mm, hidden.l3_mm, *hidden.servo_offset_deg]
    for (name, sd), a, b in zip(fit.spread.items(), fitted, true):
        assert abs(a - b) < 4 * sd + 0.02, name


def _pairs(feet, servo_deg, imu=None):
    n = len(feet)
    return KinematicPairs(
        np.asarray(feet, dtype=float),
        servo_bytes_from_deg(servo_deg),
        np.ones(n, dtype=bool),
        np.zeros((n, 3)) if imu is None else imu,
    )


def test_a_log_where_no_leg_moved_is_refused():
    feet = plan_kinematics().poses_mm
    frozen = np.tile([0.0, 48.0, 14.0], (len(feet), 4, 1))  # servos never left the stand
    with pytest.raises(ArtifactError, match="no leg moved"):
        fit_kinematics(_pairs(feet, frozen))


def test_a_log_where_one_leg_did_not_move_names_it():
    hidden = TRUTHS[1]
    good = simulate_pairs(hidden, plan_kinematics().poses_mm)
    servo = good.servo_deg.copy()
    servo[:, 2] = [0.0, 48.0, 14.0]  # RL held
    with pytest.raises(ArtifactError, match="RL shoulder, RL thigh, RL calf"):
        fit_kinematics(_pairs(good.feet_mm, servo))


def test_read_backs_that_do_not_follow_any_leg_are_refused():
    # Servos that lag their commands by a pose-dependent load (as when the legs carry the
    # body): 2-3 degrees, ten byte steps of the shoulder.
    hidden = TRUTHS[2]
    good = simulate_pairs(hidden, plan_kinematics().poses_mm)
    rng = np.random.default_rng(0)
    sagged = good.servo_deg + rng.normal(0.0, 2.0, good.servo_deg.shape)
    with pytest.raises(ArtifactError, match="do not follow the foot commands"):
        fit_kinematics(_pairs(good.feet_mm, sagged))


def test_a_body_that_tilts_while_the_legs_move_is_refused():
    good = simulate_pairs(TRUTHS[1], plan_kinematics().poses_mm)
    imu = np.zeros((len(good.feet_mm), 3))
    imu[:, 1] = np.linspace(-4.0, 4.0, len(imu))  # pitching 8 degrees
    with pytest.raises(ArtifactError, match="pitch range 8.0 deg"):
        fit_kinematics(_pairs(good.feet_mm, good.servo_deg, imu))


def _write_log(path, header=None, poses=2, end=True):
    head = {"type": "header", "schema_version": 1, "kind": "kinematics", "firmware": "X"}
    head.update(header or {})
    lines = [json.dumps(head)]
    for i in range(poses):
        lines.append(
            json.dumps(
                {
                    "type": "pose",
                    "index": i,
                    "wire_mm": [[0.0, 0.0, 105.0]] * 4,
                    "readback_bytes": bytemaps.encode_motor_angles(
                        np.tile([0, 48, 14.0], (4, 1))
                    ).hex(),
                    "settled": True,
                }
            )
        )
    if end:
        lines.append(json.dumps({"type": "end", "completed": True}))
    path.mkdir(parents=True, exist_ok=True)
    (path / "kinematics.jsonl").write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"end": False}, "truncated"),
        ({"header": {"schema_version": 7}}, "schema version 1"),
        ({"header": {"kind": "servos"}}, "not a kinematic one"),
    ],
)
def test_bad_logs_are_refused_naming_the_file(tmp_path, kwargs, message):
    log = _write_log(tmp_path / "run", **kwargs)
    with pytest.raises(ArtifactError, match=message) as err:
        load_kinematic_logs([log])
    assert str(log) in err.value.cause


def test_an_unfinished_session_is_refused(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "kinematics.jsonl.part").write_text("{}\n")
    with pytest.raises(ArtifactError, match="unfinished session"):
        load_kinematic_logs([tmp_path / "run"])


def test_self_consistency_standing_pairs_are_refused_and_lifted_ones_recover():
    """The MuJoCo robot (servo dynamics, gravity) on the project's own IK, no wire: on a
    stand the fit recovers the hidden truth; standing on the floor the same session is
    refused."""
    from dogzilla_gait.envs.emulated_body import SimBody

    hidden = Calibration(TRUTHS[2])
    plan = plan_kinematics(grid=(3, 2, 3), step_mm=6.0)

    def session(lifted):
        body = SimBody(calibration=hidden, lifted=lifted)
        t = 0.0
        feet, servo, imu = [], [], []
        for ramp in plan.ramps_mm:
            for sample in ramp:
                wire = bytemaps.decode_leg_positions(bytemaps.encode_leg_positions(sample))
                body.command_feet(wire, t)
                t += plan.step_period_s
            for _ in range(25):  # hold 0.5 s
                t += 0.02
                body.advance(t)
            feet.append(wire)
            servo.append(
                bytemaps.decode_motor_angles(bytemaps.encode_motor_angles(body.motor_angles_deg(t)))
            )
            imu.append(body.imu_deg(t))
        return _pairs(feet, np.array(servo), np.array(imu))

    fit = fit_kinematics(session(lifted=True))
    k, h = fit.kinematics, hidden.kinematics
    np.testing.assert_allclose(
        [k.l1_mm, k.l2_mm, k.l3_mm], [h.l1_mm, h.l2_mm, h.l3_mm], atol=TOL_MM
    )
    np.testing.assert_allclose(k.servo_offset_deg, h.servo_offset_deg, atol=TOL_DEG)
    np.testing.assert_array_equal(k.servo_sign, h.servo_sign)
    with pytest.raises(ArtifactError, match="stood on its legs|do not follow the foot commands"):
        fit_kinematics(session(lifted=False))


def test_bench_kinematics_prints_every_truth_found(capsys):
    from dogzilla_gait import cli

    assert cli.main(["bench", "kinematics", "--grid", "3", "2", "3"]) == 0
    out = capsys.readouterr().out
    assert out.count("| + - - |") >= 4 and "WRONG" not in out
    worst = out.strip().splitlines()[-1].split()  # "worst error: X mm, Y deg"
    assert float(worst[2]) < TOL_MM and float(worst[4]) < TOL_DEG
