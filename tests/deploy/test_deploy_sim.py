"""The emulator's MuJoCo body (``emulate --sim``): physics driven through the wire protocol."""

from __future__ import annotations

import json
import math
import time
from contextlib import contextmanager

import numpy as np
import pytest
from conftest import REPO
from test_deploy_cli import deploy_into_emulator, run_cli

pytest.importorskip("mujoco")

from dogzilla_gait.deploy.replay.loop import run_replay  # noqa: E402
from dogzilla_gait.deploy.replay.plan import plan_replay  # noqa: E402
from dogzilla_gait.deploy.wire.driver import Dogzilla  # noqa: E402
from dogzilla_gait.emulator.pty_emulator import PtyEmulator  # noqa: E402
from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla, make_body  # noqa: E402
from dogzilla_gait.envs.emulated_body import SimBody  # noqa: E402
from dogzilla_gait.policies.gait import GaitParams  # noqa: E402

PERIOD = 0.034
# Standing height of the home keyframe: feet 105 mm below the thigh joints, foot radius
# 6 mm (dogzilla.xml); the feet sink a little into the floor under the robot's weight.
STAND_Z_M = 0.105 + 0.006
# Servo angles of a foot 105 mm straight below its thigh joint, by hand: law of cosines
# with L2 = 60, L3 = 75 mm gives the knee angle acos(0.2) = 78.46 deg (calf servo
# 90 - 78.46), and the thigh leans back atan2(75 sin, 60 + 75 cos) = 44.42 deg.
STANCE_SERVO_DEG = np.array([0.0, 44.42, 11.54])
# A gait that walks forward in the env: `dogzilla-gait evaluate` of this gait with the
# 34 ms sample period reports 0.054 m/s over cycles 2-4 (kinematic 0.071 m/s). With a
# shorter period its fastest step turns a thigh further in 34 ms than the servos can
# (0.1 s/60 deg), and deploy refuses it.
# These tests are about walking, not link supervision: tolerate a loaded machine's stalls.
LINK_TIMEOUT_S = 0.2
WALKING = dict(xs_mm=-20.0, xg_mm=20.0, zm_mm=15.0, beta=0.75, period_s=0.75)


def hold(body: SimBody, t_from: float, t_to: float, command=None) -> float:
    """Call the body every sample period like the serving thread; return the max tilt."""
    worst = 0.0
    for t in np.arange(t_from, t_to, PERIOD):
        if command is not None:
            command(t)
        roll, pitch, _ = body.imu_deg(float(t))
        worst = max(worst, abs(roll), abs(pitch))
    return worst


def test_stand_holds_the_base_height():
    body = SimBody()
    body.stand(0.0)
    worst = hold(body, 0.0, 2.0)
    x, y, z = body.base_position_m()
    assert abs(z - STAND_Z_M) < 0.003
    assert math.hypot(x, y) < 0.005
    assert worst < 2.0
    assert body.summary()["falls"] == 0
    assert body.summary()["sim_time_s"] == pytest.approx(2.0, abs=PERIOD + 0.002)


def test_home_stance_feet_keep_it_standing_at_the_stance_angles():
    body = SimBody()
    stance = np.tile([0.0, 0.0, 105.0], (4, 1))
    worst = hold(body, 0.0, 2.0, lambda t: body.command_feet(stance, t))
    assert abs(body.base_position_m()[2] - STAND_Z_M) < 0.003
    assert worst < 2.0
    np.testing.assert_allclose(
        body.motor_angles_deg(2.0), np.tile(STANCE_SERVO_DEG, (4, 1)), atol=2
    )
    summary = body.summary()
    assert summary["commands"]["feet"] == len(np.arange(0.0, 2.0, PERIOD))
    assert summary["falls"] == 0 and summary["instabilities"] == 0


def test_motor_angles_read_back_what_was_commanded():
    body = SimBody()
    pose = np.array([[4.0, 40.0, 20.0], [-4.0, 40.0, 20.0], [4.0, 50.0, 15.0], [-4.0, 50.0, 15.0]])
    hold(body, 0.0, 1.0, lambda t: body.command_motors(pose, t))
    np.testing.assert_allclose(body.motor_angles_deg(1.0), pose, atol=2)


def test_servo_targets_are_clipped_to_the_vendor_motor_limit():
    body = SimBody()
    pose = np.tile([45.0, 44.4, 11.5], (4, 1))  # shoulder beyond MOTOR_LIMIT's 31 deg
    hold(body, 0.0, 1.0, lambda t: body.command_motors(pose, t))
    shoulder = body.motor_angles_deg(1.0)[:, 0]
    np.testing.assert_allclose(shoulder, 31.0, atol=2)


def test_simulation_time_follows_the_clock_with_a_capped_catch_up():
    body = SimBody(max_catchup_s=0.1)
    body.stand(100.0)  # anchors the clock
    body.imu_deg(100.05)
    assert body.summary()["sim_time_s"] == pytest.approx(0.05, abs=0.0021)
    body.imu_deg(150.0)  # an idle emulator: only 0.1 s more is simulated
    summary = body.summary()
    assert summary["sim_time_s"] == pytest.approx(0.15, abs=0.0041)
    assert summary["skipped_s"] == pytest.approx(49.85, abs=0.005)
    assert summary["skipped_commanded_s"] == 0.0  # nothing was commanded yet


def test_a_stalled_physics_gives_up_on_time_and_says_so():
    body = SimBody(max_step_wall_s=1e-9)  # no time at all to step
    body.command_feet(np.tile([0.0, 0.0, 105.0], (4, 1)), 0.0)
    body.imu_deg(0.2)
    summary = body.summary()
    assert summary["sim_time_s"] < 0.02  # at most a step or two of the 0.2 s
    assert summary["skipped_commanded_s"] > 0.18


def test_an_unstable_simulation_is_counted_and_reset_to_home():
    body = SimBody()
    body.stand(0.0)
    hold(body, 0.0, 0.5)
    with body.lock:
        body.data.qvel[:] = np.nan  # a blown-up state
    body.imu_deg(0.6)  # must not raise
    summary = body.summary()
    assert summary["instabilities"] == 1 and summary["instability_reasons"]
    hold(body, 0.6, 1.2)
    assert abs(body.base_position_m()[2] - STAND_Z_M) < 0.003
    assert body.summary()["instabilities"] == 1


def test_make_body_sim_is_the_mujoco_body():
    body = make_body("sim", sim_body=SimBody)
    assert isinstance(body, SimBody)
    np.testing.assert_allclose(
        body.motor_angles_deg(0.0), np.tile(STANCE_SERVO_DEG, (4, 1)), atol=0.1
    )


@pytest.mark.realtime
def test_the_emulator_lets_simulated_time_pass_while_no_frame_comes():
    body = SimBody()
    t0 = time.monotonic()  # the body's clock starts with the robot
    emu = PtyEmulator(VirtualDogzilla(body))
    emu.start()
    time.sleep(0.5)
    emu.stop()
    wall = time.monotonic() - t0
    # Without frames nothing else steps the physics; half the wall time allows for stalls of
    # a loaded machine (skipped, not caught up). Never more than the wall: no time invented.
    assert 0.5 * wall < body.summary()["sim_time_s"] <= wall
    assert abs(body.base_position_m()[2] - STAND_Z_M) < 0.003


@contextmanager
def standing_robot(body):
    """The driver on a pty emulator of ``body``, after the stand command and 0.3 s."""
    emu = PtyEmulator(VirtualDogzilla(body))
    emu.start()
    try:
        with Dogzilla(emu.path, handle_signals=False) as dog:
            dog.stand()
            time.sleep(0.3)
            yield dog
    finally:
        emu.stop()


@pytest.mark.realtime
@pytest.mark.parametrize("command", ["feet", "motors"])
def test_a_replay_through_the_pty_walks_forward(command):
    body = SimBody()
    plan = plan_replay(GaitParams(**WALKING), PERIOD, cycles=2, ramp_s=0.5, command=command)
    t0 = time.monotonic()  # the body's clock starts with the robot
    with standing_robot(body) as dog:
        report = run_replay(dog, plan, link_timeout_s=LINK_TIMEOUT_S)
        time.sleep(0.3)
        angles = dog.read_motor_angles()
        roll, pitch, _ = dog.read_imu()
    wall = time.monotonic() - t0
    assert report.completed, report.reason
    summary = body.summary()
    # the physics kept pace with the wire (half the wall time allows for a loaded
    # machine's stalls, which the body skips rather than catches up)
    assert 0.5 * wall < summary["sim_time_s"] <= wall
    # 1.5 s of gait at 0.054 m/s plus the ramps: clearly forward, and mostly straight.
    assert summary["distance_x_m"] > 0.05
    assert abs(summary["base_position_m"][1]) < 0.3 * summary["distance_x_m"]
    assert summary["falls"] == 0 and summary["instabilities"] == 0
    assert summary["max_tilt_deg"] < 20
    assert summary["commands"][command] == plan.n_samples
    # Read through the wire after the stand: the stance angles, a level body.
    np.testing.assert_allclose(angles, np.tile(STANCE_SERVO_DEG, (4, 1)), atol=3)
    assert abs(roll) < 3 and abs(pitch) < 3


def test_emulate_sim_and_deploy_walk_forward_and_log_it(tmp_path, gait_file):
    gait = gait_file("walk.json", **WALKING)
    log = tmp_path / "sim.json"
    result, code, out, err = deploy_into_emulator(
        ("--sim", "--sim-log", str(log)), gait, link_timeout_s=LINK_TIMEOUT_S
    )
    assert result.returncode == 0, result.stderr
    assert code == 0, err
    assert "sim: walked" in out and "Traceback" not in err
    summary = json.loads(log.read_text())
    assert summary["distance_x_m"] > 0.05
    assert summary["falls"] == 0 and summary["instabilities"] == 0
    assert summary["commands"]["feet"] == round(2 * 0.75 / PERIOD) + 2 * round(0.5 / PERIOD)


def test_sim_log_needs_sim_and_a_new_file(tmp_path):
    result = run_cli("emulate", "--pty", "--sim-log", str(tmp_path / "x.json"))
    assert result.returncode != 0 and "--sim-log needs --sim" in result.stderr
    existing = tmp_path / "old.json"
    existing.write_text("{}")
    result = run_cli("emulate", "--pty", "--sim", "--sim-log", str(existing))
    assert result.returncode != 0 and "exists already" in result.stderr
    assert existing.read_text() == "{}"
    assert "PTY" not in result.stdout


FAST_GAIT = REPO / "configs" / "gaits" / "fast.json"
FAST_CYCLES = 4  # the first is left out, as evaluate's warm-up cycle


@pytest.mark.realtime
@pytest.mark.parametrize("speed", [0.10, 0.20])  # the fast table's top row under all gates
def test_a_fast_row_replays_at_20_ms_at_the_speed_evaluate_reports(speed, capsys):
    from dogzilla_gait.deploy.replay.plan import PHASE_GAIT
    from dogzilla_gait.envs.evaluate import evaluate_params
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
    from dogzilla_gait.policies.gait_file import load_gait_file

    gait = load_gait_file(FAST_GAIT)
    params = gait.params_for_speed(speed)
    period = gait.sample_period_s
    assert period == pytest.approx(0.020)
    plan = plan_replay(params, period, cycles=FAST_CYCLES, ramp_s=0.5)
    gait_k = np.flatnonzero(plan.phase == PHASE_GAIT)
    # from the start of cycle 2 to the end of the last one, on the body's own clock
    first_k = int(gait_k[0] + round(params.period_s / period))
    last_k = int(gait_k[-1])
    body = SimBody()
    marks = {}

    def mark(k):
        if k in (first_k, last_k):
            marks[k] = (body.elapsed_s, body.distance_x_m)

    with standing_robot(body) as dog:
        report = run_replay(dog, plan, link_timeout_s=LINK_TIMEOUT_S, on_sample=mark)
    assert report.completed, report.reason
    (t1, x1), (t2, x2) = marks[first_k], marks[last_k]
    wire_mps = (x2 - x1) / (t2 - t1)
    env = DogzillaGaitEnv()
    try:
        evaluated = evaluate_params(env, params, speed, cycles=FAST_CYCLES)
    finally:
        env.close()
    p50, p99, worst = report.jitter_ms()
    summary = body.summary()
    with capsys.disabled():
        print(
            f"\n[fast row {speed} m/s at {period * 1000:.0f} ms] period error p50 "
            f"{p50:.3f} / p99 {p99:.3f} / max {worst:.3f} ms; heartbeats {report.heartbeats} "
            f"for {report.sent} samples; through the wire {wire_mps:.4f} m/s over "
            f"{t2 - t1:.2f} s of simulated time (whole replay {summary['mean_speed_mps']:.4f}"
            f" m/s with the ramps), evaluate {evaluated['mean_speed_mps']:.4f} m/s; "
            f"skipped {summary['skipped_commanded_s']:.3f} s of commanded time"
        )
    assert summary["falls"] == 0 and summary["instabilities"] == 0
    assert report.heartbeats <= 2 * report.sent  # two reads per period, no more
    # on the body's simulated clock, so a pause of the physics is not counted as time walked;
    # 1.1-2.1 % off at load 8 (docs/results/wire-replay.md)
    assert wire_mps == pytest.approx(evaluated["mean_speed_mps"], rel=0.10)
    # the typical sample within half a period of its slot; p50 was 2.9 ms at load 8 (same doc)
    assert p50 < 1000 * period / 2  # loose: a loaded 2-core machine
