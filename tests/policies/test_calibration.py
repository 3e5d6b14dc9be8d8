"""The calibration object: defaults, the servo mapping it carries, its file and its checks."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies import kinematics as kin
from dogzilla_gait.policies.calibration import (
    load_calibration,
    merge_kinematics,
    merge_servos,
    save_calibration,
    stance_problem,
)
from dogzilla_gait.policies.calibration_data import (
    DEFAULT_CALIBRATION,
    Calibration,
    Kinematics,
    ServoParams,
    Servos,
    ServoZero,
)

TRUTH = Kinematics(l3_mm=80.0, thigh=ServoZero(6.0, -1))


REPO_XML = Path(__file__).resolve().parents[2] / "dogzilla_gait/envs/assets/dogzilla/dogzilla.xml"


def write(tmp_path, doc, name="cal.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_defaults_are_the_thesis_spec_and_the_assumed_mapping():
    k = DEFAULT_CALIBRATION.kinematics
    # Thesis table 9: L1 31.6 mm, L2 60 mm, L3 75 mm.
    assert (k.l1_mm, k.l2_mm, k.l3_mm) == pytest.approx((31.6, 60.0, 75.0), abs=1e-12)
    # shoulder θ1 = s1, thigh θ2 = -s2, calf θ3 = 90° - s3.
    assert k.servo_sign.tolist() == [1.0, -1.0, -1.0]
    assert k.servo_offset_deg.tolist() == [0.0, 0.0, 90.0]
    np.testing.assert_array_equal(k.joint_limits_rad, kin.JOINT_LIMITS_RAD)


def test_servo_mapping_follows_the_calibration():
    # The vendor reset pose (0, 48, 14) deg on a robot whose thigh zero sits 6° forward:
    # thigh = 6 - 48 = -42°, calf = 90 - 14 = 76°.
    q = kin.servo_to_joint(np.array([0.0, 48.0, 14.0]), TRUTH)
    np.testing.assert_allclose(np.rad2deg(q), [0.0, -42.0, 76.0], atol=1e-12)
    np.testing.assert_allclose(kin.joint_to_servo(q, TRUTH), [0.0, 48.0, 14.0], atol=1e-12)
    # Without a calibration the assumed mapping: thigh -48°.
    np.testing.assert_allclose(np.rad2deg(kin.servo_to_joint(np.array([0, 48, 14.0])))[1], -48.0)
    # MOTOR_LIMIT thigh [-66, 93] through 6 - s: [-87, 72] deg.
    np.testing.assert_allclose(np.rad2deg(TRUTH.joint_limits_rad[1]), [-87.0, 72.0])
    # Thigh +70°: inside [-87, 72], outside the assumed [-93, 66].
    assert kin.within_joint_limits(np.deg2rad([0.0, 70.0, 90.0]), calibration=TRUTH)
    assert not kin.within_joint_limits(np.deg2rad([0.0, 70.0, 90.0]))


def test_geometry_reaches_forward_kinematics():
    # Calf straight down (thigh 0, calf 0): the foot is L2 + L3 = 60 + 80 mm below the thigh
    # joint, L1 = 31.6 mm out of the shoulder axis.
    feet = kin.body_to_leg_frame(
        kin.foot_position(np.zeros(3), "FL", TRUTH.geometry), "FL", TRUTH.geometry
    )
    np.testing.assert_allclose(feet, [0.0, 0.0, 140.0], atol=1e-9)


def test_file_round_trip_keeps_every_section(tmp_path):
    cal = Calibration(TRUTH, servos=Servos(thigh=ServoParams(kp=4.0)))
    path = save_calibration(tmp_path / "cal.json", cal)
    back = load_calibration(path)
    assert back == cal and back.servos.thigh.kp == 4.0 and back.servos.calf == ServoParams()
    doc = json.loads(path.read_text())
    assert doc["schema_version"] == 1
    assert doc["kinematics"]["thigh"] == {"servo_offset_deg": 6.0, "servo_sign": -1}


def test_merge_replaces_kinematics_and_keeps_the_servo_section(tmp_path):
    path = write(tmp_path, {"schema_version": 1, "servos": {"calf": {"kp": 5.0}}})
    merged = merge_kinematics(path, TRUTH)
    doc = json.loads(path.read_text())
    assert doc["servos"]["calf"]["kp"] == 5.0 and doc["kinematics"]["l3_mm"] == 80.0
    assert merged.kinematics == TRUTH
    fresh = merge_kinematics(tmp_path / "new.json", TRUTH)  # a missing file is created
    assert load_calibration(tmp_path / "new.json") == fresh


@pytest.mark.parametrize(
    "section, key",
    [
        ({"l2_mm": -60.0}, "kinematics.l2_mm"),
        ({"l3_mm": 0}, "kinematics.l3_mm"),
        ({"thigh": {"servo_offset_deg": 6.0, "servo_sign": 2}}, "kinematics.thigh.servo_sign"),
        ({"thigh": {"servo_offset_deg": 6.0, "servo_sign": True}}, "kinematics.thigh.servo_sign"),
        (
            {"calf": {"servo_offset_deg": math.nan, "servo_sign": -1}},
            "kinematics.calf.servo_offset_deg",
        ),
        (
            {"calf": {"servo_offset_deg": "90", "servo_sign": -1}},
            "kinematics.calf.servo_offset_deg",
        ),
        ({"calf": {"servo_sign": -1}}, "kinematics.calf.servo_offset_deg"),
        ({"l4_mm": 10.0}, "kinematics.l4_mm"),
        ({"thigh": {"servo_offset_deg": 0, "servo_sign": -1, "gain": 1}}, "kinematics.thigh.gain"),
    ],
)
def test_bad_values_are_refused_naming_key_and_file(tmp_path, section, key):
    path = tmp_path / "bad.json"
    # json.dumps writes NaN as the literal NaN, which json.loads reads back.
    path.write_text(json.dumps({"schema_version": 1, "kinematics": section}))
    with pytest.raises(ConfigError) as err:
        load_calibration(path)
    assert key in err.value.cause and str(path) in err.value.cause
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "doc, key",
    [
        ({"schema_version": 2}, "schema_version"),
        ({"kinematics": {}}, "schema_version"),
        ({"schema_version": 1, "kinematic": {}}, "kinematic"),
    ],
)
def test_wrong_schema_and_unknown_sections_are_refused(tmp_path, doc, key):
    path = write(tmp_path, doc)
    with pytest.raises(ConfigError, match=key):
        load_calibration(path)


def test_a_geometry_that_cannot_reach_the_stance_is_refused_with_the_reason(tmp_path):
    # Thigh 40 + calf 50 = 90 mm cannot reach a foot 105 mm below the thigh joint.
    short = {"schema_version": 1, "kinematics": {"l2_mm": 40.0, "l3_mm": 50.0}}
    with pytest.raises(ConfigError, match=r"out of reach .*\(reach 10-90 mm"):
        load_calibration(write(tmp_path, short))
    # A calf zero 60° off: the stance's calf angle 78.5° needs servo 150 - 78.5 = 71.5°,
    # beyond MOTOR_LIMIT's 57°.
    twisted = Kinematics(calf=ServoZero(150.0, -1))
    assert "calf servo at 71.5 deg, outside MOTOR_LIMIT [-73, 57]" in stance_problem(twisted)
    assert stance_problem(DEFAULT_CALIBRATION.kinematics) is None
    assert stance_problem(TRUTH) is None


def test_servo_section_defaults_to_the_xml_servo_and_round_trips(tmp_path):
    # The nominal servo is the one the packaged MJCF declares (its <default> class).
    xml = REPO_XML.read_text()
    assert 'kp="5.59" kv="0.036"' in xml and 'damping="0.0419"' in xml
    assert 'armature="0.00056" frictionloss="0.0172"' in xml
    nominal = ServoParams()
    assert (nominal.kp, nominal.kv, nominal.damping) == (5.59, 0.036, 0.0419)
    assert (nominal.armature, nominal.frictionloss) == (0.00056, 0.0172)
    path = write(tmp_path, {"schema_version": 1, "servos": {"thigh": {"kp": 3.5, "delay_s": 0.07}}})
    merged = merge_servos(path, Servos(calf=ServoParams(deadband_rad=0.01), fit={"logs": ["x"]}))
    doc = json.loads(path.read_text())
    assert set(doc["servos"]) == {"shoulder", "thigh", "calf", "fit"}
    assert doc["servos"]["calf"]["deadband_rad"] == 0.01 and doc["servos"]["thigh"]["kp"] == 5.59
    assert load_calibration(path).servos == merged.servos


@pytest.mark.parametrize(
    "servos, named",
    [
        ({"calf": {"kp": -1.0}}, "servos.calf.kp"),
        ({"thigh": {"kv": -0.01}}, "servos.thigh.kv"),
        ({"thigh": {"gain": 1.0}}, "servos.thigh.gain"),
        ({"knee": {"kp": 1.0}}, "servos.knee"),
        ({"calf": {"delay_s": 40.0}}, "servos.calf.delay_s"),
        ({"calf": {"kp": "5"}}, "servos.calf.kp"),
    ],
)
def test_bad_servo_sections_are_refused_by_key_and_the_file_is_kept(tmp_path, servos, named):
    path = write(tmp_path, {"schema_version": 1, "servos": servos})
    before = path.read_text()
    with pytest.raises(ConfigError) as err:
        load_calibration(path)
    assert named in str(err.value) and "\n" not in err.value.cause
    with pytest.raises(ConfigError):
        merge_servos(path, Servos())
    assert path.read_text() == before  # nothing half-written
