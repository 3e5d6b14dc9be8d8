"""When the emulator's MuJoCo body samples a read and applies a command, within a 2 ms step.

A real servo samples its angle when the request arrives and acts on a command from the
moment it arrives (plus its delay), not on the simulator's grid.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

pytest.importorskip("mujoco")

import mujoco  # noqa: E402

from dogzilla_gait.envs.emulated_body import SimBody  # noqa: E402
from dogzilla_gait.policies.calibration_data import Calibration, ServoParams, Servos  # noqa: E402
from dogzilla_gait.policies.kinematics import joint_to_servo  # noqa: E402

# A servo whose ctrl is the step mean of the delayed commands alone: no deadband, a speed
# limit no command here reaches.
PLAIN = ServoParams(delay_s=0.065, deadband_rad=0.0, max_speed_radps=1000.0)
STEP_DEG = np.tile([10.0, 30.0, 30.0], (4, 1))  # a large step away from the stand pose


def _swinging_body(calibration=None):
    """A lifted body 30 ms into a large step of every joint (moving fast), on its grid."""
    body = SimBody(calibration=calibration, lifted=True, max_step_wall_s=10.0)
    body.advance(0.0)
    body.command_motors(STEP_DEG, 0.0)
    body.advance(0.030 + 0.065 * (calibration is not None))
    return body


def test_a_motor_read_reports_the_joints_at_the_moment_the_request_arrived():
    body = _swinging_body()
    dt = body.dt
    t_grid = float(body.data.time)
    # MuJoCo's own state at t_grid + 0.7 dt: the same state stepped once by 0.7 dt.
    model = copy.deepcopy(body.model)
    model.opt.timestep = 0.7 * dt
    data = copy.copy(body.data)
    mujoco.mj_step(model, data)
    truth = joint_to_servo(data.qpos[body.ids.qpos_adr].reshape(4, 3))
    at_grid = joint_to_servo(body.joint_angles_rad())
    read = body.motor_angles_deg(t_grid + 0.7 * dt)
    moved = np.abs(truth - at_grid).max()
    assert moved > 0.2  # deg: the joints move fast, the grid's state is not the read's
    # Interpolated between the steps around it: off by the curvature over one step only.
    assert np.abs(read - truth).max() < 0.05 * moved
    assert float(body.data.time) == t_grid  # the step after was undone


@pytest.mark.parametrize("servos", [False, True], ids=["nominal", "calibrated-servos"])
def test_reads_between_steps_leave_the_motion_unchanged(servos):
    cal = Calibration(servos=Servos(PLAIN, PLAIN, PLAIN)) if servos else None
    quiet, asked = (SimBody(calibration=cal, lifted=True, max_step_wall_s=10.0) for _ in "ab")
    rng = np.random.default_rng(0)
    stand = quiet.motor_angles_deg(0.0)
    asked.motor_angles_deg(0.0)
    t = 0.0
    for k in range(60):
        t += 0.02 + rng.uniform(-0.003, 0.003)
        cmd = stand + 15.0 * np.sin(k / 5.0)
        quiet.command_motors(cmd, t)
        asked.command_motors(cmd, t)
        for r in np.sort(rng.uniform(0.0, 0.017, 5)):
            asked.motor_angles_deg(t + r)
    quiet.advance(t + 0.1)
    asked.advance(t + 0.1)
    np.testing.assert_allclose(asked.data.qpos, quiet.data.qpos, rtol=0, atol=1e-12)


def test_a_command_acts_from_its_arrival_plus_the_delay_inside_a_step():
    body = SimBody(calibration=Calibration(servos=Servos(PLAIN, PLAIN, PLAIN)), lifted=True)
    acts = body.ids.actuators
    prior = body.data.ctrl[acts].copy()
    body.advance(0.0)
    body.advance(0.100)
    body.command_motors(STEP_DEG, 0.1013)  # arrives 1.3 ms into the step from 0.100 s
    body.advance(0.166)  # the step from 0.164 s ran on the old command
    np.testing.assert_allclose(body.data.ctrl[acts], prior, rtol=0, atol=1e-12)
    body.advance(0.168)  # the step from 0.166 s: the new command from 0.1663 s, 85 % of it
    during = body.data.ctrl[acts].copy()
    body.advance(0.170)
    new = body.data.ctrl[acts].copy()
    moving = np.abs(new - prior) > 1e-3
    assert moving.sum() >= 8
    share = (during[moving] - prior[moving]) / (new[moving] - prior[moving])
    np.testing.assert_allclose(share, (0.168 - 0.1663) / 0.002, rtol=0, atol=1e-6)
