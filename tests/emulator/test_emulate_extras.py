"""``emulate --sim``'s steering extras: the walked path, per-foot friction, a drifting gyro."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import mujoco  # noqa: E402

# The deploy tests' subprocess helpers, imported as those tests import them.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from test_deploy_cli import run_cli, start_emulator, stop_process  # noqa: E402

from dogzilla_gait.deploy.replay.loop import run_replay  # noqa: E402
from dogzilla_gait.deploy.replay.plan import plan_replay  # noqa: E402
from dogzilla_gait.deploy.wire.driver import Dogzilla  # noqa: E402
from dogzilla_gait.emulator.pty_emulator import PtyEmulator  # noqa: E402
from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla  # noqa: E402
from dogzilla_gait.envs.emulated_body import SimBody  # noqa: E402
from dogzilla_gait.policies.gait import GaitParams  # noqa: E402

PERIOD = 0.034
WALKING = dict(xs_mm=-20.0, xg_mm=20.0, zm_mm=15.0, beta=0.75, period_s=0.75)
FOOT_GEOMS = ("FL_foot_collision", "FR_foot_collision", "RL_foot_collision", "RR_foot_collision")


def yaw_of_quat_deg(w: float, x: float, y: float, z: float) -> float:
    """ZYX yaw of a unit quaternion (deg), written out here from the rotation matrix:
    atan2(R[1, 0], R[0, 0])."""
    r10 = 2.0 * (x * y + w * z)
    r00 = 1.0 - 2.0 * (y * y + z * z)
    return math.degrees(math.atan2(r10, r00))


def same_angle(a_deg: float, b_deg: float, tol_deg: float) -> bool:
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0) < tol_deg


@pytest.mark.realtime
def test_the_path_follows_the_base_and_its_yaw_is_the_quaternion_s():
    body = SimBody(foot_friction=(0.5, 1.0, 0.5, 1.0))
    emu = PtyEmulator(VirtualDogzilla(body))  # the robot's reset puts the body at home
    start_yaw = math.radians(40.0)
    with body.lock:  # turn the whole robot to 40 deg before anything moves
        body.data.qpos[3:7] = [math.cos(start_yaw / 2), 0.0, 0.0, math.sin(start_yaw / 2)]
        mujoco.mj_forward(body.model, body.data)
    plan = plan_replay(GaitParams(**WALKING), PERIOD, cycles=1, ramp_s=0.3, command="feet")
    emu.start()
    try:
        with Dogzilla(emu.path, handle_signals=False) as dog:
            dog.stand()
            time.sleep(0.2)
            report = run_replay(dog, plan, link_timeout_s=0.2)
    finally:
        emu.stop()
    assert report.completed, report.reason
    summary = body.summary()
    path = np.array(summary["path"])
    assert path[0, 0] == 0.0  # from the first motion command
    span_s = path[-1, 0] - path[0, 0]
    assert span_s > 1.0 and len(path) >= 10 * span_s  # at least 10 rows per second
    assert np.all(np.diff(path[:, 0]) > 0)
    with body.lock:
        x, y = body.data.qpos[0:2]
        quat = body.data.qpos[3:7].copy()
    truth = yaw_of_quat_deg(*quat)
    assert same_angle(summary["final_yaw_deg"], truth, 1e-6)
    # The last row is at most one row period old: its pose is the base's, within a step.
    assert same_angle(path[-1, 3], truth, 2.0)
    assert math.hypot(path[-1, 1] - x, path[-1, 2] - y) < 0.01
    assert same_angle(path[0, 3], 40.0, 2.0)
    assert path[-1, 1] - path[0, 1] > 0.005  # it walked, along its own 40 deg heading


def test_foot_friction_lands_on_the_foot_geoms_and_their_contacts():
    friction = (0.3, 0.7, 1.1, 1.5)
    body = SimBody(foot_friction=friction)
    ids = [mujoco.mj_name2id(body.model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in FOOT_GEOMS]
    np.testing.assert_allclose(body.model.geom_friction[ids, 0], friction)
    body.stand(0.0)
    body.advance(0.3)
    with body.lock:  # the contact solver uses the foot's friction (the feet's priority)
        used = {
            int(c.geom1 if c.geom1 in ids else c.geom2): float(c.friction[0])
            for c in body.data.contact[: body.data.ncon]
        }
    for geom, mu in zip(ids, friction):
        assert used[geom] == pytest.approx(mu)
    assert body.summary()["world"]["foot_friction"] == list(friction)


@pytest.mark.realtime
def test_the_imu_yaw_read_over_the_wire_drifts_at_the_given_rate(tmp_path):
    log = tmp_path / "sim.json"
    rate = 12.0
    proc, port = start_emulator("--sim", "--imu-yaw-drift", str(rate), "--sim-log", str(log))
    try:
        with Dogzilla(port, handle_signals=False) as dog:
            dog.stand()
            dog.write_leg_positions(np.tile([0.0, 0.0, 105.0], (4, 1)))  # starts the path
            readings = []
            for _ in range(4):
                readings.append((time.monotonic(), dog.read_imu().yaw_deg))
                time.sleep(0.4)
    finally:
        code, _, err = stop_process(proc)
    assert code == 0, err
    (t0, yaw0), (t1, yaw1) = readings[0], readings[-1]
    # The standing robot does not turn: the reading's change is the drift (a read's round
    # trip, a few ms, is the timing tolerance).
    assert (yaw1 - yaw0) / (t1 - t0) == pytest.approx(rate, rel=0.05)
    summary = json.loads(log.read_text())
    assert abs(summary["final_yaw_deg"]) < 1.0  # the true yaw does not drift
    assert summary["world"]["imu_yaw_drift_degps"] == rate
    assert len(summary["path"]) >= 10


@pytest.mark.parametrize(
    "args, message",
    [
        (["--sim", "--foot-friction", "1,1,1"], "is not four numbers"),
        (["--sim", "--foot-friction", "1,x,1,1"], "is not four numbers"),
        (["--sim", "--foot-friction", "0.5,-1,1,1"], "--foot-friction of FR is -1"),
        (["--sim", "--foot-friction", "0.5,nan,1,1"], "--foot-friction of FR is nan"),
        (["--foot-friction", "1,1,1,1"], "--foot-friction need --sim"),
        (["--imu-yaw-drift", "3"], "--imu-yaw-drift need --sim"),
        (["--sim", "--imu-yaw-drift", "inf"], "--imu-yaw-drift inf is not a rate"),
    ],
)
def test_bad_steering_options_are_one_line_errors_before_the_pty(args, message):
    result = run_cli("emulate", "--pty", "--duration", "5", *args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    cause, *fix = result.stderr.strip().splitlines()  # the project's error: cause, then fix
    assert message in cause and len(fix) == 1 and "fix:" in fix[0]
    assert "PTY " not in result.stdout
