"""The closed loop through the pty on a simulated robot on a slope with a payload.

The emulator's body (``emulate --sim --slope-deg D --payload-g G``) is the residual env's
model in the same world, and its IMU reads against gravity; these tests check that
(a) the observation deploy builds from what the wire reads equals the env's for the same
state, (b) a closed-loop run through the wire walks at the speed the env's evaluation of
that world gives, within 10 %, and (c) on that world the closed loop tilts less and keeps
its speed where the open-loop gait (the same table replayed) tilts more and slows down.

The policy is ``tests/deploy/data/residual-uphill.npz``:
``dogzilla-gait train --config configs/residual-uphill.yaml`` exported with
``dogzilla-gait export RUN_DIR --policy``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import REPO
from test_deploy_cli import deploy_into_emulator, run_cli

pytest.importorskip("mujoco")

import mujoco  # noqa: E402

from dogzilla_gait.deploy.closed_loop import loop as closed_loop  # noqa: E402
from dogzilla_gait.deploy.closed_loop import plan as closed_loop_plan
from dogzilla_gait.deploy.replay.loop import run_replay  # noqa: E402
from dogzilla_gait.deploy.replay.plan import measured_stance, plan_replay  # noqa: E402
from dogzilla_gait.deploy.wire import (
    bytemaps,  # noqa: E402
)
from dogzilla_gait.deploy.wire.driver import Dogzilla  # noqa: E402
from dogzilla_gait.emulator.pty_emulator import PtyEmulator  # noqa: E402
from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla  # noqa: E402
from dogzilla_gait.envs import randomization  # noqa: E402
from dogzilla_gait.envs.emulated_body import SimBody  # noqa: E402
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv  # noqa: E402
from dogzilla_gait.policies.actor import load_policy  # noqa: E402
from dogzilla_gait.policies.gait_file import load_gait_file  # noqa: E402

POLICY = REPO / "tests" / "deploy" / "data" / "residual-uphill.npz"
FAST_GAIT = REPO / "configs" / "gaits" / "fast.json"
SPEED = 0.25
SLOPE_DEG = 6.0
PAYLOAD_KG = 0.150
CYCLES = 24  # of the 0.25 m/s row's 0.262 s: 314 policy ticks, the first cycle left out
LINK_TIMEOUT_S = 0.5  # a loaded machine's stalls (and late replies) are not the robot's silence
JOINT_STEP_RAD = math.radians(0.62)  # the coarsest servo byte step (thigh)


def _world_ranges(slope_deg, payload_kg):
    """The emulator's world as the env's disturbance ranges (low = high)."""
    x, y, z = (
        1000 * v for v in SimBody(slope_deg=slope_deg, payload_kg=payload_kg).world.payload_offset_m
    )
    return randomization.DisturbanceRanges.none().replace(
        slope_pitch_deg=(slope_deg, slope_deg),
        payload_kg=(payload_kg, payload_kg),
        payload_offset_x_mm=(x, x),
        payload_offset_y_mm=(y, y),
        payload_offset_z_mm=(z, z),
        latency_s=(0.0, 0.0),  # the emulator applies a frame when it arrives
    )


def test_standing_on_a_slope_the_imu_reads_the_slope():
    pitches = {}
    for slope in (SLOPE_DEG, -SLOPE_DEG):
        body = SimBody(slope_deg=slope, payload_kg=PAYLOAD_KG)
        emu = PtyEmulator(VirtualDogzilla(body))
        emu.start()
        try:
            with Dogzilla(emu.path, handle_signals=False) as dog:
                dog.stand()
                time.sleep(1.0)
                roll, pitch, _ = dog.read_imu()
        finally:
            emu.stop()
        assert abs(roll) < 0.5
        pitches[slope] = pitch
    # the body stands parallel to the floor: its pitch against gravity is the slope's
    # (the payload 30 mm forward leans it a little), and the other way on the way down
    assert abs(abs(pitches[SLOPE_DEG]) - SLOPE_DEG) < 1.0
    assert abs(pitches[SLOPE_DEG] + pitches[-SLOPE_DEG]) < 1.0


def test_the_observation_from_the_wire_is_the_envs_for_the_same_state():
    env = DogzillaResidualEnv(
        target_speed_mps=SPEED,
        servo_readback=True,
        disturb=True,
        disturbances=_world_ranges(SLOPE_DEG, PAYLOAD_KG),
    )
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(40):  # walking, with some residuals: a state that is not the stance
        env.step(rng.uniform(-0.5, 0.5, env.action_space.shape))
    mujoco.mj_forward(env.model, env.data)  # the sensors of this very state
    reading = env._reading()
    env._seen = env._seen_before = reading
    expected = env._observation()

    # the same state in the emulator's body (after the robot's reset); it must not step
    # while it is read
    body = SimBody(max_catchup_s=1e-9, slope_deg=SLOPE_DEG, payload_kg=PAYLOAD_KG)
    robot = VirtualDogzilla(body)
    with body.lock:
        body.data.qpos[:] = env.data.qpos
        body.data.qvel[:] = env.data.qvel
        mujoco.mj_forward(body.model, body.data)
    policy = load_policy(POLICY)
    layout = closed_loop_plan.loop_layout(policy)
    layout = closed_loop_plan.LoopLayout(
        layout.actions, True, 1, layout.period_s
    )  # with the servo reads
    emu = PtyEmulator(robot)
    emu.start()
    try:
        with Dogzilla(emu.path, handle_signals=False) as dog:
            replies = [dog.read(r.address, r.n) for r in layout.reads]
    finally:
        emu.stop()
    wire = closed_loop_plan.decode_reading(replies)
    step = closed_loop_plan.ClosedLoopStep(policy, layout, env.params, SPEED, wire)
    step.phase, step.prev_action = env.phase, env._prev_action.copy()
    built = step.observation()
    # IMU float32 degrees through the wire, speed, phase, last action: identical
    np.testing.assert_array_equal(built[:20], expected[:20])
    # the servo angles through one byte each: within half the coarsest step
    np.testing.assert_allclose(built[20:], expected[20:], atol=JOINT_STEP_RAD / 2 + 1e-6)
    assert abs(float(bytemaps.decode_float(replies[1])) - reading[1]) == 0.0


def _wire_run(policy, slope, payload_kg, closed):
    """Stand, then the closed loop (or the table replayed open loop) through the pty.

    Returns the speed along x over the policy's ticks after the first table cycle (on the
    body's clock), the body's summary with the mean tilt over those ticks, their number
    and the report."""
    gait = load_gait_file(FAST_GAIT)
    params = gait.params_for_speed(SPEED)
    period = gait.sample_period_s
    body = SimBody(slope_deg=slope, payload_kg=payload_kg)
    marks = {}
    emu = PtyEmulator(VirtualDogzilla(body))
    emu.start()
    try:
        with Dogzilla(emu.path, handle_signals=False) as dog:
            dog.stand()
            time.sleep(0.5)
            stance = measured_stance(dog.read_motor_angles())
            if closed:
                layout = closed_loop_plan.loop_layout(policy)
                plan = closed_loop_plan.plan_closed_loop(
                    policy, layout, params, SPEED, cycles=CYCLES, stance_mm=stance
                )
                n_ramp, n_gait = plan.n_ramp, plan.n_ticks
            else:
                plan = plan_replay(params, period, cycles=CYCLES, stance_mm=stance)
                n_ramp = int(round(1.0 / period))
                n_gait = plan.n_samples - 2 * n_ramp
            first = n_ramp + int(round(params.period_s / period))
            last = n_ramp + n_gait - 1

            def mark(k, *_):
                if k in (first, last):
                    marks[k] = (body.elapsed_s, body.distance_x_m, body.tilt_integral_deg_s)

            if closed:
                report = closed_loop.run_closed_loop(
                    dog, plan, link_timeout_s=LINK_TIMEOUT_S, on_tick=mark
                )
            else:
                report = run_replay(dog, plan, link_timeout_s=LINK_TIMEOUT_S, on_sample=mark)
    finally:
        emu.stop()
    assert report.completed, report.reason
    (t1, x1, a1), (t2, x2, a2) = marks[first], marks[last]
    summary = body.summary()
    summary["window_mean_tilt_deg"] = (a2 - a1) / (t2 - t1)
    return (x2 - x1) / (t2 - t1), summary, last - first, report


def _env_speed(policy, slope, payload_kg, ticks_skipped, ticks):
    """The env's evaluation of the same world: the policy every tick, the tick speeds
    averaged over the same ticks as the wire run's."""
    env = DogzillaResidualEnv(
        target_speed_mps=SPEED,
        disturb=True,
        disturbances=_world_ranges(slope, payload_kg),
        max_duration_s=(ticks_skipped + ticks + 1) * 0.02,
    )
    obs, _ = env.reset(seed=0)
    speeds, tilts = [], []
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        speeds.append(info.get("speed_mps", 0.0))
        tilts.append(info.get("tilt_max_deg", 90.0))
        if terminated or truncated:
            break
    assert not terminated
    return float(np.mean(speeds[ticks_skipped : ticks_skipped + ticks])), max(tilts)


@pytest.mark.slow  # a long real-time walk, open and closed loop, up to three times each
@pytest.mark.realtime
def test_closed_loop_on_a_slope_with_a_payload_agrees_with_the_env_and_beats_open_loop(capsys):
    policy = load_policy(POLICY)
    # A run on a stale reading (a read unanswered in time) or with simulated time skipped
    # is one this machine was too busy to run in real time: made again, up to three runs,
    # the one closest to real time judged. (Seen: 24 stale ticks and 31 ms skipped with a
    # PPO training beside it walked 0.168 m/s against the env's 0.205; runs with 0-7 stale
    # ticks walked 0.194-0.211.)
    runs = []
    for _ in range(3):
        run = _wire_run(policy, SLOPE_DEG, PAYLOAD_KG, True)
        late = (run[3].stale_ticks, run[1]["skipped_commanded_s"])
        runs.append((late, run))
        if late == (0, 0.0):
            break
        with capsys.disabled():
            print(f"\n[closed loop] {late[0]} stale ticks, {late[1]:.3f} s skipped: once more")
    closed_mps, closed, ticks, report = min(runs, key=lambda r: r[0])[1]
    open_mps, opened, _, _ = _wire_run(policy, SLOPE_DEG, PAYLOAD_KG, False)
    params = load_gait_file(FAST_GAIT).params_for_speed(SPEED)
    skipped = int(round(params.period_s / 0.02))
    env_mps, env_tilt = _env_speed(policy, SLOPE_DEG, PAYLOAD_KG, skipped, ticks)
    residual = np.abs(np.asarray(report.residuals_mm))
    with capsys.disabled():
        print(
            f"\n[{SLOPE_DEG:g} deg uphill, {1000 * PAYLOAD_KG:g} g] through the wire: closed "
            f"loop {closed_mps:.4f} m/s, tilt mean {closed['window_mean_tilt_deg']:.2f} / max "
            f"{closed['max_tilt_deg']:.2f} deg, {closed['falls']} falls; open loop "
            f"{open_mps:.4f} m/s, tilt mean {opened['window_mean_tilt_deg']:.2f} / max "
            f"{opened['max_tilt_deg']:.2f} deg, {opened['falls']} falls; env {env_mps:.4f} "
            f"m/s, max tilt {env_tilt:.2f} deg; |residual| mean {residual.mean():.2f} mm; "
            f"{report.stale_ticks} of {len(report.residuals_mm)} ticks on a stale reading; "
            f"skipped {closed['skipped_commanded_s']:.3f} / {opened['skipped_commanded_s']:.3f} s"
        )
    assert closed["falls"] == 0 and closed["instabilities"] == 0
    # (b) the wire and the env agree on the closed loop's speed in this world (stale ticks
    # slow it: the run closest to real time of up to three is judged, see above)
    assert closed_mps == pytest.approx(env_mps, rel=0.10)
    # (c) the requirement: on this world the table open loop slows down (its 0.25 m/s row
    # walks about 0.15 m/s 6 deg uphill with 150 g) and tilts more; the closed loop keeps
    # more of its speed and tilts less over the same ticks
    assert abs(closed_mps - SPEED) < abs(open_mps - SPEED)
    assert closed["window_mean_tilt_deg"] < opened["window_mean_tilt_deg"]


def test_emulate_with_a_slope_and_deploy_with_a_policy_from_the_command_line(tmp_path):
    log = tmp_path / "sim.json"
    world = ("--sim", "--slope-deg", str(SLOPE_DEG), "--payload-g", "150", "--sim-log", str(log))
    result, code, out, err = deploy_into_emulator(
        world, FAST_GAIT, "--policy", str(POLICY), "--speed", str(SPEED),
        settle_s=0.5, link_timeout_s=LINK_TIMEOUT_S,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "policy ticks" in result.stdout and "stop and stand sent" in result.stdout
    assert code == 0, err
    import json

    summary = json.loads(log.read_text())
    assert summary["world"]["slope_pitch_deg"] == SLOPE_DEG
    assert summary["world"]["payload_kg"] == pytest.approx(0.150)
    assert summary["falls"] == 0 and summary["distance_x_m"] > 0.05


def test_the_world_flags_need_sim_and_sane_values():
    result = run_cli("emulate", "--pty", "--slope-deg", "6")
    assert result.returncode != 0 and "need --sim" in result.stderr
    result = run_cli("emulate", "--pty", "--sim", "--slope-deg", "30")
    assert result.returncode != 0 and "steeper than 20 deg" in result.stderr
    assert "Traceback" not in result.stderr and "PTY" not in result.stdout
