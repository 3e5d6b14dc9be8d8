"""A calibration's servo section as a model variant: native terms, ctrl path, hash, env."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs import servo_ctrl
from dogzilla_gait.envs.emulated_body import SimBody
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.policies.calibration_data import Calibration, ServoParams, Servos
from dogzilla_gait.policies.gait_file import model_hash

ODD = ServoParams(kp=3.9, kv=0.05, damping=0.03, frictionloss=0.02, armature=0.001,
                  delay_s=0.066, deadband_rad=0.01, max_speed_radps=6.0)  # fmt: skip


def play_oracle(x, band, y0):
    """The play operator written out for one scalar signal (Krasnosel'skii-Pokrovskii)."""
    y, out = y0, []
    for v in x:
        if v - y > band:
            y = v - band
        elif y - v > band:
            y = v + band
        out.append(y)
    return np.array(out)


def test_deadband_is_the_play_operator_column_by_column():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(0, 0.004, (400, 3)), axis=0)
    x[100:150] = x[99]  # a stretch where nothing moves
    band = np.array([0.0, 0.005, 0.02])
    out = servo_ctrl.deadband_ctrl(x, band, np.zeros(3))
    for j in range(3):
        np.testing.assert_allclose(out[:, j], play_oracle(x[:, j], band[j], 0.0), atol=1e-12)
    assert np.abs(out - x).max() <= band.max() + 1e-12


def test_servo_section_sets_mujocos_own_servo_terms():
    cal = Calibration(servos=Servos(thigh=ODD))
    m = model_lib.load_model(calibration=cal)
    ids = consts.lookup_ids(m)
    thigh = ids.actuators[1::3]
    np.testing.assert_allclose(m.actuator_gainprm[thigh, 0], 3.9)
    np.testing.assert_allclose(m.actuator_biasprm[thigh, 1:3], [[-3.9, -0.05]] * 4)
    np.testing.assert_allclose(m.dof_damping[ids.dof_adr[1::3]], 0.03)
    np.testing.assert_allclose(m.dof_frictionloss[ids.dof_adr[1::3]], 0.02)
    np.testing.assert_allclose(m.dof_armature[ids.dof_adr[1::3]], 0.001)
    # The other kinds keep the XML's servo.
    nominal = model_lib.load_model()
    np.testing.assert_array_equal(
        m.actuator_gainprm[ids.actuators[0::3]], nominal.actuator_gainprm[ids.actuators[0::3]]
    )


def test_model_hash_names_the_calibration_not_its_provenance():
    base = model_hash()
    assert model_hash(calibration=Calibration()) == base
    assert model_hash(calibration=Calibration(servos=Servos())) == base
    odd = Calibration(servos=Servos(ODD, ODD, ODD))
    again = Calibration(servos=Servos(ODD, ODD, ODD, fit={"date": "another day"}))
    assert model_hash(calibration=odd) != base
    assert model_hash(calibration=odd) == model_hash(calibration=again)


def test_emulator_body_delays_slews_and_deadbands_commands():
    # The delay: a step command reaches the servos delay_s later (MuJoCo's own ctrl).
    cal = Calibration(servos=Servos(ODD, ODD, ODD))
    body = SimBody(calibration=cal, lifted=True)
    start = body.data.ctrl[body.ids.actuators].copy()
    body.advance(0.0)
    body.advance(0.1)
    servo = np.tile([0.0, 60.0, 14.0], (4, 1))
    body.command_motors(servo, 0.1)
    body.advance(0.1 + 0.060)
    np.testing.assert_allclose(body.data.ctrl[body.ids.actuators], start)  # not yet
    body.advance(0.1 + 0.070)
    moved = body.data.ctrl[body.ids.actuators] - start
    # 4 ms after landing, the slewed target moved at 6 rad/s: 2-3 steps of 2 ms.
    thigh = np.abs(moved[1::3])
    assert np.all(thigh > 0.0) and np.all(thigh <= 6.0 * 0.006 + 1e-9)
    body.advance(1.0)
    final = body.data.ctrl[body.ids.actuators]
    target = np.radians(-60.0 + 0.0)  # thigh joint = -servo (assumed servo zero)
    np.testing.assert_allclose(final[1::3], target + 0.01, atol=1e-9)  # trails by the band


def test_env_takes_a_calibration_file_and_runs(tmp_path):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps({"schema_version": 1, "servos": Servos(ODD, ODD, ODD).to_dict()}))
    env = DogzillaGaitEnv(calibration=str(path), max_cycles=1, settle_s=0.1)
    assert env.latency_s == pytest.approx(0.066)
    np.testing.assert_allclose(env.servo_speed_limit_radps, 6.0)
    ids = consts.lookup_ids(env.model)
    np.testing.assert_allclose(env.model.actuator_gainprm[ids.actuators, 0], 3.9)
    env.reset(seed=0)
    _, reward, *_ = env.step(env.action_space.sample() * 0)
    assert np.isfinite(reward)
    assert isinstance(env.model, mujoco.MjModel)
