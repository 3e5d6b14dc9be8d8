"""``deploy --policy``: the closed loop's pure step by hand, its refusals, its link budget.

No simulator here: the expected numbers are worked out by hand (the observation table of
``policies/residual_obs.py``, the residual map, 10 bits a byte at 115200 baud and the
vendor's 1 ms gap), and the robot is the emulator's kinematic body behind a real pty.
The simulated robot on slopes and payloads: ``test_closed_loop_sim.py``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import REPO
from test_deploy_cli import blocked_env, run_cli, start_emulator, stop_process  # noqa: F401

from dogzilla_gait.deploy.closed_loop import loop as closed_loop
from dogzilla_gait.deploy.closed_loop import plan as closed_loop_plan
from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.policies.actor import load_policy
from dogzilla_gait.policies.gait import leg_frame_targets
from dogzilla_gait.policies.gait_file import load_gait_file, model_hash
from dogzilla_gait.policies.residual import action_layout
from dogzilla_gait.policies.residual_obs import observation_layout

FAST_GAIT = REPO / "configs" / "gaits" / "fast.json"
SPEED = 0.1  # the fast table's row the servos follow at 20 ms
RESIDUAL_MM = (10.0, 5.0, 10.0)
PHASE_RATE = 0.25


def residual_metadata(servo=False, period_s=0.02, latency=1):
    """A DogzillaResidual-v0 policy's metadata, from the layouts' own functions."""
    actions = action_layout(RESIDUAL_MM, PHASE_RATE)
    obs = observation_layout(tuple(a[0] for a in actions), servo)
    return {
        "kind": "dogzilla-gait/policy",
        "schema_version": 1,
        "env_id": "DogzillaResidual-v0",
        "model_hash": model_hash(),
        "control_period_s": period_s,
        "acts_every": "control_tick",
        "observation": {
            "fields": [{"name": n, "unit": u, "scale": s, "privileged": False} for n, u, s in obs],
            "latency_ticks": latency,
        },
        "action": {
            "map": "linear",
            "fields": [{"name": n, "low": lo, "high": hi} for n, lo, hi in actions],
        },
        "network": {"hidden_layers": 0, "activation": "tanh"},
        "normalization": {"enabled": False},
        "trajectory_generator": load_gait_file(FAST_GAIT).to_dict(),
    }


def write_policy(path, meta, weight=None, bias=None, mean=None, var=None):
    """A policy file of no hidden layer: action = weight @ obs + bias (hand-checkable)."""
    n_obs = len(meta["observation"]["fields"])
    n_act = len(meta["action"]["fields"])
    arrays = {
        "metadata": np.array(json.dumps(meta)),
        "action_weight": np.zeros((n_act, n_obs), np.float32) if weight is None else weight,
        "action_bias": np.zeros(n_act, np.float32) if bias is None else bias,
        "action_low": -np.ones(n_act, np.float32),
        "action_high": np.ones(n_act, np.float32),
    }
    if mean is not None:
        arrays["obs_mean"], arrays["obs_var"] = mean, var
    np.savez(path, **arrays)
    return path


def _first_reading():
    return closed_loop_plan.Reading(np.array([3.0, -6.0]))


def test_the_step_builds_the_observation_of_the_table_and_adds_the_residuals(tmp_path):
    meta = residual_metadata()
    n_obs = len(meta["observation"]["fields"])
    # action 0 (FL_dx_mm) = 0.5 * obs[0] (roll / 0.5 rad), everything else 0.
    weight = np.zeros((13, n_obs), np.float32)
    weight[0, 0] = 0.5
    policy = load_policy(write_policy(tmp_path / "p.npz", meta, weight=weight))
    layout = closed_loop_plan.loop_layout(policy)
    params = load_gait_file(FAST_GAIT).params_for_speed(SPEED)
    step = closed_loop_plan.ClosedLoopStep(policy, layout, params, SPEED, _first_reading())
    step.observe(closed_loop_plan.Reading(np.array([4.0, -5.0])))
    obs = step.observation()
    roll, pitch = math.radians(4.0), math.radians(-5.0)
    hand = [
        roll / 0.5,
        pitch / 0.5,
        (roll - math.radians(3.0)) / 0.02 / 2.0,
        (pitch - math.radians(-6.0)) / 0.02 / 2.0,
        SPEED / 0.2,
        0.0,  # sin(2 pi 0)
        1.0,  # cos(2 pi 0)
    ] + [0.0] * 13
    np.testing.assert_allclose(obs, hand, rtol=1e-6, atol=1e-7)
    tick = step.act()
    a0 = 0.5 * float(np.float32(roll / 0.5))
    dx = -10.0 + (a0 + 1.0) / 2.0 * 20.0  # the linear map onto [-10, 10] mm
    tg, _ = leg_frame_targets(params, np.array([0.0]))
    expected = tg[0].copy()
    expected[0, 0] += dx
    np.testing.assert_allclose(tick.feet_mm, expected, atol=0.05)  # the 1024-point table
    assert tick.residual_mm[0, 0] == pytest.approx(dx, rel=1e-6)
    # the phase runs at rate 0 (action 12 is 0): one tick of T
    assert step.phase == pytest.approx(0.02 / params.period_s)
    # next tick the action it sent is in the observation
    assert step.observation()[7] == pytest.approx(a0, rel=1e-6)


def test_a_policy_trained_two_ticks_late_sees_a_reading_one_tick_later(tmp_path):
    policy = load_policy(write_policy(tmp_path / "p.npz", residual_metadata(latency=2)))
    layout = closed_loop_plan.loop_layout(policy)
    params = load_gait_file(FAST_GAIT).params_for_speed(SPEED)
    step = closed_loop_plan.ClosedLoopStep(policy, layout, params, SPEED, _first_reading())
    step.observe(closed_loop_plan.Reading(np.array([4.0, -5.0])))
    assert step.observation()[0] == pytest.approx(math.radians(3.0) / 0.5)
    step.observe(closed_loop_plan.Reading(np.array([7.0, -5.0])))
    assert step.observation()[0] == pytest.approx(math.radians(4.0) / 0.5)


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda m: m.update(acts_every="gait_cycle"), "not every control tick"),
        (
            lambda m: m["observation"]["fields"].insert(
                4, {"name": "true_speed_mps", "unit": "m/s", "scale": 0.2, "privileged": True}
            ),
            "observes true_speed_mps, which the driver cannot read",
        ),
        (lambda m: m["observation"]["fields"][0].update(scale=1.0), "observes imu_roll_rad"),
        (lambda m: m["observation"].update(latency_ticks=0), "latency 0 ticks"),
        (lambda m: m["action"]["fields"][0].update(name="xs_mm"), "is not foot residuals"),
    ],
)
def test_a_layout_the_driver_cannot_run_is_refused(tmp_path, change, words):
    meta = residual_metadata()
    change(meta)
    policy = load_policy(write_policy(tmp_path / "p.npz", meta))
    with pytest.raises(ArtifactError, match=words):
        closed_loop_plan.loop_layout(policy)


def _deploy(policy, *extra, gait=FAST_GAIT, env=None):
    return run_cli(
        "deploy", str(gait), "--policy", str(policy), "--speed", str(SPEED), *extra, env=env
    )


def test_dry_run_prints_the_tick_budget_with_the_awaited_replies(tmp_path):
    policy = write_policy(tmp_path / "p.npz", residual_metadata())
    result = _deploy(policy, "--dry-run", "--cycles", "2")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    # LEG_POS: 8 + 12 bytes; a read request 8 + 1, an IMU reply 8 + 4 (the frame layout)
    assert "LEG_POS: 20 B out" in out
    assert "IMU_ROLL (0x62, 4 B): 9 B out, reply of 12 B awaited" in out
    assert "IMU_PITCH (0x63, 4 B): 9 B out, reply of 12 B awaited" in out
    # (38 + 24) bytes * 10 bit / 115200 + 3 commands * 1 ms = 8.382 ms of 20 ms
    line_ms = (38 + 24) * 10 / 115200 * 1000 + 3.0
    assert f"38 B out, 24 B in, 3 commands 1 ms apart: {line_ms:.2f} ms" in out
    assert f"{100 * line_ms / 20:.1f} % of the period" in out
    assert "port not opened" in out


def test_dry_run_runs_without_mujoco_gymnasium_torch(tmp_path, blocked_env):  # noqa: F811
    policy = write_policy(tmp_path / "p.npz", residual_metadata())
    result = _deploy(policy, "--dry-run", env=blocked_env)
    assert result.returncode == 0, result.stderr
    assert "IMU_PITCH" in result.stdout


def test_an_observation_that_cannot_be_read_within_the_period_is_refused(tmp_path):
    # servo read-back at 10 ms: + MOTOR_ANGLE, 9 B out and 8 + 12 B in:
    # (47 + 44) * 10 / 115200 + 4 ms = 11.90 ms > 10 ms
    policy = write_policy(tmp_path / "p.npz", residual_metadata(servo=True, period_s=0.01))
    result = _deploy(policy, "--dry-run")
    assert result.returncode != 0
    need_ms = (47 + 44) * 10 / 115200 * 1000 + 4.0
    assert "cannot be read within the 10.0 ms period" in result.stderr
    assert f"{need_ms:.2f} ms" in result.stderr and "Traceback" not in result.stderr
    # the same at 20 ms fits
    policy = write_policy(tmp_path / "q.npz", residual_metadata(servo=True))
    result = _deploy(policy, "--dry-run")
    assert result.returncode == 0, result.stderr
    assert "MOTOR_ANGLE (0x50, 12 B): 9 B out, reply of 20 B awaited" in result.stdout
    # one byte per frame: 12 frames of 9 B + the two IMU reads, 14 commands: 27.02 ms
    policy = write_policy(tmp_path / "r.npz", residual_metadata())
    result = _deploy(policy, "--dry-run", "--per-byte")
    need_ms = (12 * 9 + 18 + 24) * 10 / 115200 * 1000 + 14.0
    assert result.returncode != 0 and f"{need_ms:.2f} ms" in result.stderr


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda m: m.update(schema_version=2), "schema_version 2 is not supported"),
        (lambda m: m.update(model_hash="0000000000000000"), "trained on robot model 0000"),
        (
            lambda m: m["observation"]["fields"].append(
                {"name": "margin_m", "unit": "m", "scale": 0.05, "privileged": True}
            ),
            "cannot read through the wire",
        ),
    ],
)
def test_a_bad_policy_file_is_one_line_with_a_fix(tmp_path, change, words):
    meta = residual_metadata()
    change(meta)
    result = _deploy(write_policy(tmp_path / "p.npz", meta), "--dry-run")
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 2 and words in lines[0] and lines[1].startswith("  fix: ")
    assert "Traceback" not in result.stderr


def test_a_policy_on_another_gait_table_is_refused(tmp_path):
    policy = write_policy(tmp_path / "p.npz", residual_metadata())
    result = _deploy(policy, "--dry-run", gait=REPO / "configs" / "gaits" / "thesis.json")
    assert result.returncode != 0
    assert "not the gait table the policy was trained on" in result.stderr


@pytest.mark.parametrize("row_speed, refused", [(0.30, False), (SPEED, True)])
def test_only_the_row_at_the_commanded_speed_must_be_the_trained_one(tmp_path, row_speed, refused):
    # the policy was trained on a table whose row at row_speed had a 1 mm higher step
    meta = residual_metadata()
    rows = meta["trajectory_generator"]["per_speed"]
    row = next(r for r in rows if r["target_speed_mps"] == row_speed)
    row["zm_mm"] += 1.0
    result = _deploy(write_policy(tmp_path / "p.npz", meta), "--dry-run")
    if refused:  # deploy would send residuals learnt on another trajectory
        assert result.returncode != 0
        assert f"its row at {SPEED:g} m/s differs" in result.stderr
    else:  # the 0.30 m/s row is never sent at 0.1 m/s
        assert result.returncode == 0, result.stderr


def _nan_policy(path):
    """A valid file whose action is NaN: no hidden layer, variance 0 and epsilon 1e-300
    scale every non-zero observation entry past float32 (inf), and the action adds
    +inf (cos of the phase, 1 at the start) and -inf (the speed, 0.5)."""
    meta = residual_metadata()
    meta["normalization"] = {"enabled": True, "epsilon": 1e-300, "clip_obs": 1e300}
    n_obs = len(meta["observation"]["fields"])
    weight = np.zeros((13, n_obs), np.float32)
    weight[0, 6], weight[0, 4] = 1.0, -1.0
    zeros = np.zeros(n_obs)
    return write_policy(path, meta, weight=weight, mean=zeros, var=zeros)


def test_a_nan_action_stops_the_loop_with_stop_and_stand(tmp_path):
    policy = _nan_policy(tmp_path / "nan.npz")
    with np.errstate(all="ignore"):
        start = np.eye(20)[6] + 0.5 * np.eye(20)[4]  # cos 1, speed 0.5
        assert np.isnan(load_policy(policy).mean_action(start)[0])
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    try:
        # a generous silence budget: a late reply on a loaded machine is not what this tests
        result = _deploy(
            policy, "--port", path, "--ramp", "0.2", "--settle", "0.2", "--link-timeout", "0.3"
        )
    finally:
        stop_process(proc)
    assert result.returncode != 0
    assert "the policy's action is not finite" in result.stderr
    assert "stop and stand sent" in result.stderr
    assert "Traceback" not in result.stderr and "Warning" not in result.stderr
    writes = [json.loads(line) for line in record.read_text().splitlines()]
    writes = [w for w in writes if w["mode"] in protocol.WRITE_MODES]
    leg_pos = [i for i, w in enumerate(writes) if w["address"] == registers.LEG_POS]
    # the ramp-in, 0.2 s of 20 ms samples, and nothing of the policy
    assert len(leg_pos) == 10
    after = [(w["address"], w["data"]) for w in writes[leg_pos[-1] + 1 :]]
    # vendor stop: VX, VY 128, mark time 0, VYAW 128; then stand: 0x5D = 1
    assert after[:5] == [(0x30, "80"), (0x31, "80"), (0x3C, "00"), (0x32, "80"), (0x5D, "01")]


STOP_AND_STAND = [registers.VX, registers.VY, registers.MARK_TIME, registers.VYAW, registers.STAND]


def _write_addresses(record):
    frames = [json.loads(line) for line in record.read_text().splitlines()]
    return [f["address"] for f in frames if f["mode"] in protocol.WRITE_MODES]


def _deploy_process(policy, port, *extra):
    import subprocess
    import sys

    args = [sys.executable, "-m", "dogzilla_gait", "deploy", str(FAST_GAIT), "--policy",
            str(policy), "--speed", str(SPEED), "--port", port, "--settle", "0.2", "--ramp",
            "0.2", "--link-timeout", "0.3", *extra]  # fmt: skip
    return subprocess.Popen(args, cwd=str(REPO), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def test_ctrl_c_in_the_closed_loop_stops_and_stands(tmp_path):
    import signal
    import time

    policy = write_policy(tmp_path / "p.npz", residual_metadata())
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    try:
        deploy = _deploy_process(policy, path, "--duration", "20")
        end = time.monotonic() + 30
        while time.monotonic() < end:  # the policy's ticks are under way
            text = record.read_text() if record.exists() else ""
            if text.count(f'"address": {registers.LEG_POS},') >= 20:
                break
            time.sleep(0.05)
        deploy.send_signal(signal.SIGINT)
        out, err = deploy.communicate(timeout=30)
    finally:
        stop_process(proc)
    assert deploy.returncode == 128 + signal.SIGINT, out + err
    assert "stopped by SIGINT" in err and "Traceback" not in err
    writes = _write_addresses(record)
    assert writes[-5:] == STOP_AND_STAND
    assert 20 <= writes.count(registers.LEG_POS) < 20 / 0.02


@pytest.mark.realtime
def test_a_robot_gone_silent_ends_the_closed_loop_with_stop_and_stand(tmp_path):
    policy = write_policy(tmp_path / "p.npz", residual_metadata())
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record), "--silent-after", "2.0")
    try:
        deploy = _deploy_process(policy, path, "--duration", "20")
        out, err = deploy.communicate(timeout=60)
    finally:
        stop_process(proc)
    assert deploy.returncode != 0
    assert "no reply from the robot" in err and "Traceback" not in err
    writes = _write_addresses(record)
    assert writes[-5:] == STOP_AND_STAND  # written, although the robot no longer answers
    # stopped within 1 s of the silence, plus deploy's start-up (the 0.3 s budget, 0.7 s left
    # for lateness); deploy must also reach its loop within the 2 s, before the silence
    assert writes.count(registers.LEG_POS) < 3.0 / 0.02


def test_the_loop_sends_the_table_plus_the_residuals_on_a_fixed_schedule(tmp_path, emulator):
    from test_deploy_replay import HALF_STEP, decode_by_hand

    from dogzilla_gait.deploy.wire.driver import Dogzilla
    from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM

    meta = residual_metadata()
    n_obs = len(meta["observation"]["fields"])
    # a constant action: every residual at 0.1 of its bound (dx = +1 mm, dy = +0.5 mm,
    # dz = +1 mm), phase rate 0.1 * 0.25 = +0.025 (small enough that the first tick's jump
    # from the ramp's end stays within what the servos follow on the fast table's swing)
    bias = np.full(13, 0.1, np.float32)
    policy = load_policy(write_policy(tmp_path / "p.npz", meta, bias=bias))
    layout = closed_loop_plan.loop_layout(policy)
    params = load_gait_file(FAST_GAIT).params_for_speed(SPEED)
    plan = closed_loop_plan.plan_closed_loop(policy, layout, params, SPEED, cycles=1, ramp_s=0.2)
    assert n_obs == 20 and plan.n_ramp == 10
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        report = closed_loop.run_closed_loop(dog, plan, link_timeout_s=0.3)
    assert report.completed, report.reason
    sent = [decode_by_hand(r.frame.data) for r in emulator.writes(registers.LEG_POS)]
    assert len(sent) == plan.n_samples
    # the deadlines: t0 + k * period, whatever the sends' jitter
    np.testing.assert_allclose(np.diff(report.deadlines), 0.02, atol=1e-9)
    # policy tick i is at phase i * 0.02 / T * 1.025; its feet the table's plus the residual
    residual = np.array([1.0, 0.5, 1.0])
    for i in range(plan.n_ticks):
        phase = i * 0.02 / params.period_s * 1.025
        t = np.array([(phase % 1.0) * params.period_s])
        tg = leg_frame_targets(params, t)[0][0]
        want = np.clip(tg + residual, LEG_LIMIT_MM[:, 0], LEG_LIMIT_MM[:, 1])
        got = sent[plan.n_ramp + i]
        assert np.all(np.abs(got - want) <= HALF_STEP + 0.06), f"tick {i}"  # + the table
    # the ramp-out ends at the stance the ramp-in started from
    np.testing.assert_allclose(sent[-1], sent[0], atol=1e-9)
    assert [r.frame.address for r in emulator.writes()[-5:]] == STOP_AND_STAND


def test_a_residual_step_the_servos_cannot_follow_is_not_sent(tmp_path, emulator):
    from dogzilla_gait.deploy.wire.driver import Dogzilla
    from dogzilla_gait.errors import SafetyError

    # residuals of 0.9 of their bounds from the first tick: the FL foot 10.8 mm off the
    # ramp's last target in one 20 ms tick, a calf turn of about 14 deg (servo: 12 deg)
    bias = np.full(13, 0.9, np.float32)
    policy = load_policy(write_policy(tmp_path / "p.npz", residual_metadata(), bias=bias))
    layout = closed_loop_plan.loop_layout(policy)
    params = load_gait_file(FAST_GAIT).params_for_speed(SPEED)
    plan = closed_loop_plan.plan_closed_loop(policy, layout, params, SPEED, cycles=1, ramp_s=0.2)
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        with pytest.raises(SafetyError, match="jumps further than the servos can follow"):
            closed_loop.run_closed_loop(dog, plan, link_timeout_s=0.3)
    assert len(emulator.writes(registers.LEG_POS)) == plan.n_ramp  # the ramp-in, nothing after
    assert [r.frame.address for r in emulator.writes()[-5:]] == STOP_AND_STAND


def test_lost_replies_make_stale_ticks_and_no_replies_end_the_loop(tmp_path, make_emulator):
    from dogzilla_gait.deploy.wire.driver import Dogzilla

    policy = load_policy(write_policy(tmp_path / "p.npz", residual_metadata()))
    layout = closed_loop_plan.loop_layout(policy)
    params = load_gait_file(FAST_GAIT).params_for_speed(SPEED)
    plan = closed_loop_plan.plan_closed_loop(policy, layout, params, SPEED, cycles=1, ramp_s=0.2)
    # 2 % of the reply bytes lost (a 12-byte reply cut one time in five): a tick whose
    # reply is cut acts on the reading before, and the loop goes on
    noisy = make_emulator(drop=0.02, seed=1)
    with Dogzilla(noisy.path, handle_signals=False) as dog:
        report = closed_loop.run_closed_loop(dog, plan, link_timeout_s=0.3)
    assert report.completed, report.reason
    assert report.stale_ticks > 0 and report.heartbeat_failures > 0
    # every reply lost: the first reading never comes, nothing moves, stop and stand sent
    deaf = make_emulator(drop=1.0)
    with Dogzilla(deaf.path, handle_signals=False) as dog:
        report = closed_loop.run_closed_loop(dog, plan, link_timeout_s=0.3)
    assert not report.completed and "before the start" in report.reason
    assert deaf.writes(registers.LEG_POS) == [] and report.stop_sent
    assert [r.frame.address for r in deaf.writes()[-5:]] == STOP_AND_STAND


def test_a_policy_on_the_servo_angles_reads_them_every_tick(tmp_path, emulator):
    from dogzilla_gait.deploy.wire.driver import Dogzilla

    policy = load_policy(write_policy(tmp_path / "p.npz", residual_metadata(servo=True)))
    layout = closed_loop_plan.loop_layout(policy)
    assert layout.servo_readback and [r.name for r in layout.reads][-1] == "MOTOR_ANGLE"
    params = load_gait_file(FAST_GAIT).params_for_speed(SPEED)
    plan = closed_loop_plan.plan_closed_loop(policy, layout, params, SPEED, cycles=1, ramp_s=0.2)
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        report = closed_loop.run_closed_loop(dog, plan, link_timeout_s=0.3)
    assert report.completed, report.reason
    reads = [r.frame.address for r in emulator.received if r.frame.mode == protocol.MODE_READ]
    reads = reads[: reads.index(registers.VX)]  # the loop's, not the stop confirmation's
    # a tick reads roll, pitch, servo angles in that order; every answered tick all three
    answered = report.heartbeats - report.heartbeat_failures
    assert answered > 0 and reads.count(registers.MOTOR_ANGLE) >= answered
    for i, address in enumerate(reads):
        if address == registers.MOTOR_ANGLE:
            assert reads[i - 2 : i] == [registers.IMU_ROLL, registers.IMU_PITCH]
