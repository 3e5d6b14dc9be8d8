"""``deploy --policy`` of a command policy (``DogzillaCommand-v0``, one decision every half
cycle): its refusals before the port opens, the decisions against the env's, its link
budget, and runs into the emulator (kinematic body, and MuJoCo through ``--sim``).

The policies are written by hand (no training): a small random network, or a network of no
hidden layer whose action is worked out by hand; their metadata comes from the layouts'
own functions, not from deploy.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_deploy_cli import blocked_env, run_cli, start_emulator, stop_process  # noqa: F401

from dogzilla_gait.deploy.command_loop import plan as command_plan
from dogzilla_gait.deploy.steering.schedule import Segment
from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.errors import ArtifactError, ParameterError, SafetyError
from dogzilla_gait.policies import command_gait, command_obs
from dogzilla_gait.policies.actor import load_policy
from dogzilla_gait.policies.gait_file import model_hash
from dogzilla_gait.policies.steer import Twist

BOX = [[-0.15, 0.30], [-0.10, 0.10], [-1.5, 1.5]]
STOP_AND_STAND = [registers.VX, registers.VY, registers.MARK_TIME, registers.VYAW, registers.STAND]


def command_metadata(**changes):
    """A DogzillaCommand-v0 policy's metadata, from the layouts' own functions."""
    obs = command_obs.observation_layout(command_gait.ACTION_NAMES)
    meta = {
        "kind": "dogzilla-gait/policy",
        "schema_version": 1,
        "env_id": "DogzillaCommand-v0",
        "model_hash": model_hash(),
        "control_period_s": 0.02,
        "acts_every": "half_cycle",
        "observation": {
            "fields": [{"name": n, "unit": u, "scale": s, "privileged": False} for n, u, s in obs]
        },
        "action": {
            "map": "linear",
            "fields": [
                {"name": n, "low": lo, "high": hi} for n, lo, hi in command_gait.action_layout()
            ],
        },
        "network": {"hidden_layers": 1, "activation": "tanh"},
        "normalization": {"enabled": False},
        "base_params": command_gait.base_gait().to_dict(),
        "command_box": BOX,
    }
    meta.update(changes)
    return meta


def write_policy(path, meta=None, seed=0, hidden=32, **arrays):
    """A policy file: one hidden layer of ``hidden`` tanh units of random weights (scale
    0.3; ``hidden`` 0: none), or the arrays given."""
    meta = command_metadata() if meta is None else meta
    n_obs, n_act = len(meta["observation"]["fields"]), len(meta["action"]["fields"])
    rng = np.random.default_rng(seed)
    data = {
        "metadata": np.array(json.dumps(meta)),
        "action_weight": (0.3 * rng.standard_normal((n_act, hidden or n_obs))).astype(np.float32),
        "action_bias": np.zeros(n_act, np.float32),
        "action_low": -np.ones(n_act, np.float32),
        "action_high": np.ones(n_act, np.float32),
    }
    if hidden:
        data["hidden_0_weight"] = (0.3 * rng.standard_normal((hidden, n_obs))).astype(np.float32)
        data["hidden_0_bias"] = np.zeros(hidden, np.float32)
    data.update(arrays)
    np.savez(path, **data)
    return path


def residual_policy(path):
    """A DogzillaResidual-v0 policy (acts every control tick)."""
    from test_closed_loop import residual_metadata
    from test_closed_loop import write_policy as write_residual

    return write_residual(path, residual_metadata())


def deploy(policy, *args, port=None):
    extra = ["--port", port] if port else []
    return run_cli("deploy", "--policy", str(policy), *args, *extra)


# ---------------------------------------------------------------------------------------
# refused before the port opens: one line, no motion frame
# ---------------------------------------------------------------------------------------
def _path(tmp_path, text):
    p = tmp_path / "path.json"
    p.write_text(text)
    return str(p)


REFUSALS = {
    "gait-cycle policy": (
        lambda t: write_policy(t / "p.npz", command_metadata(acts_every="gait_cycle")),
        lambda t: ["--vx", "0.1", "--duration", "2"],
        "acts every gait_cycle, not every half cycle",
    ),
    "residual policy with --vx": (
        lambda t: residual_policy(t / "r.npz"),
        lambda t: ["--vx", "0.1", "--duration", "2"],
        "acts every control_tick, not every half cycle",
    ),
    "command outside the box": (
        lambda t: write_policy(t / "p.npz"),
        lambda t: ["--vx", "0.5", "--duration", "2"],
        "vx 0.5 m/s is outside the policy's command box [-0.15, 0.3] m/s",
    ),
    "yaw rate outside the box": (
        lambda t: write_policy(t / "p.npz"),
        lambda t: ["--yaw-rate", "-2", "--duration", "2"],
        "yaw rate -2 rad/s is outside the policy's command box",
    ),
    "path with NaN": (
        lambda t: write_policy(t / "p.npz"),
        lambda t: [
            "--path",
            _path(t, '[{"vx": 0.1, "duration_s": 1}, {"vx": NaN, "duration_s": 1}]'),
        ],
        "segment 1: vx = nan is not finite",
    ),
    "path with a negative duration": (
        lambda t: write_policy(t / "p.npz"),
        lambda t: ["--path", _path(t, '[{"vx": 0.1, "duration_s": -1}]')],
        "segment 0: duration -1 s is not a positive time",
    ),
    "path segment outside the box": (
        lambda t: write_policy(t / "p.npz"),
        lambda t: [
            "--path",
            _path(t, '[{"vx": 0.1, "duration_s": 1}, {"vy": 0.2, "duration_s": 1}]'),
        ],
        "segment 1: vy 0.2 m/s is outside the policy's command box",
    ),
    "a gait file with a command policy": (
        lambda t: write_policy(t / "p.npz"),
        lambda t: ["configs/gaits/thesis.json", "--vx", "0.1"],
        "a command policy walks its own gait",
    ),
    "another period": (
        lambda t: write_policy(t / "p.npz"),
        lambda t: ["--vx", "0.1", "--period", "0.034"],
        "--period 0.034: the command policy streams at 0.02 s",
    ),
    "another model": (
        lambda t: write_policy(t / "p.npz", command_metadata(model_hash="0" * 16)),
        lambda t: ["--vx", "0.1"],
        "the policy was trained on robot model 0000000000000000",
    ),
    "another action layout": (
        lambda t: write_policy(
            t / "p.npz",
            command_metadata(
                action={
                    "map": "linear",
                    "fields": [
                        {"name": n, "low": -1.0, "high": 1.0} for n in command_gait.ACTION_NAMES
                    ],
                }
            ),
        ),
        lambda t: ["--vx", "0.1"],
        "is not the command gait's",
    ),
}


@pytest.mark.realtime
@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_bad_input_is_one_line_and_no_motion_frame(tmp_path, case):
    make_policy, make_args, expected = REFUSALS[case]
    policy = make_policy(tmp_path)
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    try:
        result = deploy(policy, *make_args(tmp_path), port=path)
    finally:
        stop_process(proc)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    # the CLI's one error: the cause on one line, the fix on the next
    assert len(lines) == 2 and expected in lines[0], result.stderr
    assert lines[0].startswith("dogzilla-gait: error: ") and lines[1].startswith("  fix: ")
    assert "Traceback" not in result.stderr
    frames = (
        [json.loads(line) for line in record.read_text().splitlines()] if record.exists() else []
    )
    assert frames == []  # refused before the port opened: not one frame, motion or other


# ---------------------------------------------------------------------------------------
# pure parts
# ---------------------------------------------------------------------------------------
def test_half_cycles_per_segment_and_their_samples():
    # 2 s = 13.3 half cycles of 0.15 s -> 13; at least one per segment
    segments = [Segment(Twist(0.1, 0, 0), 2.0), Segment(Twist(0, 0, 1.0), 0.01)]
    halves = command_plan.half_commands(segments)
    assert len(halves) == 14 and halves[12] == Twist(0.1, 0, 0) and halves[13] == Twist(0, 0, 1.0)
    # 8 and 7 samples of 20 ms in turn: 14 halves = 7 cycles of 15 samples
    assert command_plan.gait_ticks(14) == 7 * 15 and command_plan.gait_ticks(1) == 8


def test_the_tick_budget_is_counted_by_hand():
    # LEG_POS: 55 00 LEN MODE ADDR + 12 B + CHK 00 AA = 20 B; a float read: 9 B out, a
    # reply of 4 B data + 8 B frame = 12 B; 3 reads: 47 B out, 36 B in, 4 commands.
    plan = command_plan.plan_command_loop(
        load_policy(write_policy_tmp()), [Segment(Twist(0.1, 0, 0), 1.0)], ramp_s=0.5
    )
    budget = command_plan.command_tick_budget(plan, protocol.MODE_WRITE, False, 115200)
    assert (budget.bytes_out, budget.bytes_in, budget.commands) == (47, 36, 4)
    assert budget.tick_s == pytest.approx((47 + 36) * 10 / 115200 + 4 * 0.001)  # 11.20 ms
    assert budget.fits and budget.load == pytest.approx(0.560, abs=1e-3)
    per_byte = command_plan.command_tick_budget(plan, protocol.MODE_WRITE, True, 115200)
    assert per_byte.commands == 15 and not per_byte.fits  # 12 one-byte frames do not fit


def write_policy_tmp(seed=0):
    import tempfile
    from pathlib import Path

    return write_policy(Path(tempfile.mkdtemp()) / "p.npz", seed=seed)


def test_a_residual_policy_is_refused_with_the_cause_and_the_fix(tmp_path):
    with pytest.raises(ArtifactError) as info:
        command_plan.command_box(load_policy(residual_policy(tmp_path / "r.npz")))
    assert "control_tick, not every half cycle" in info.value.cause
    assert "deploy GAIT.json --policy" in info.value.fix


def test_commands_outside_the_box_name_the_segment():
    box = tuple(tuple(b) for b in BOX)
    segments = [Segment(Twist(0.1, 0, 0), 1.0), Segment(Twist(0.1, 0, 1.6), 1.0)]
    with pytest.raises(ParameterError, match=r"p.json: segment 1: yaw rate 1.6 rad/s"):
        command_plan.require_in_box(segments, box, "p.json")
    command_plan.require_in_box(segments[:1], box, "p.json")  # inside: nothing raised


def test_a_jump_between_samples_is_refused_before_it_is_sent():
    stance = np.tile([0.0, 0.0, 105.0], (4, 1))
    moved = stance.copy()
    moved[0, 0] += 20.0  # 20 mm in 20 ms: far beyond 10.5 rad/s of the servos
    with pytest.raises(SafetyError, match="jump further than the servos can follow"):
        command_plan.checked_frames(np.stack([stance, moved]), None, None, 0, 1, False)
    frames, last = command_plan.checked_frames(stance[None], None, None, 0, 1, False)
    assert len(frames) == 1 and last[1].shape == (1, 4, 3)


def test_the_decisions_are_the_envs(tmp_path):
    """The robot's decisions on the env's own IMU readings are the env's observations and
    gaits, half cycle by half cycle (the env's reset reading at gait tick 0)."""
    pytest.importorskip("mujoco")
    from dogzilla_gait.envs.command_env import DogzillaCommandEnv

    policy = load_policy(write_policy(tmp_path / "p.npz", seed=3))
    twist = Twist(0.15, 0.03, 0.4)
    env = DogzillaCommandEnv(command=(twist.vx_mps, twist.vy_mps, twist.wz_radps))
    obs, _ = env.reset(seed=5)
    step = command_plan.CommandStep(policy)
    reading = command_plan.ImuReading(env._imu_deg, 0)
    decision = step.first(reading, twist)
    for half in range(1, 8):
        np.testing.assert_allclose(decision.observation, obs, atol=1e-6)
        obs, _, terminated, _, info = env.step(decision.action)
        assert not terminated
        np.testing.assert_allclose(decision.gait.strokes_mm, info["strokes_mm"], atol=1e-9)
        assert decision.gait.zm_mm == pytest.approx(info["zm_mm"])
        last_tick = int(command_gait.half_cycle_ticks(half - 1)[-1])
        decision = step.next(half, command_plan.ImuReading(env._imu_deg, last_tick), twist)
    env.close()


def test_heading_hold_turns_the_policy_back_by_the_pi_s_first_step(tmp_path):
    """The robot read 10 deg right of the reference: the PI asks kp * e + ki * e * dt
    = 0.180 rad/s, slewed to 2 quanta of 0.05 (0.10 rad/s), added to the yaw rate the
    policy sees; at the box's edge there is no room and the command stays as asked."""
    from dogzilla_gait.deploy.steering.heading import HeadingHold

    policy = load_policy(write_policy(tmp_path / "p.npz", seed=3))
    wz_index = [name for name, _, _ in command_obs.observation_layout(
        command_gait.ACTION_NAMES)].index("command_wz_radps")  # fmt: skip
    for wz, expected in ((0.0, 0.10), (1.5, 1.5)):
        held = command_plan.CommandStep(policy, hold=HeadingHold(), wz_box=(-1.5, 1.5))
        free = command_plan.CommandStep(policy)
        for step in (held, free):
            step.first(command_plan.ImuReading((0.0, 0.0, 0.0), 0), Twist(0.1, 0.0, wz))
        turned = 0.0 + np.degrees(wz * command_gait.HALF_S) - 10.0  # 10 deg short
        seen = [
            step.next(1, command_plan.ImuReading((0.0, 0.0, turned), 7), Twist(0.1, 0.0, wz))
            for step in (held, free)
        ]
        assert seen[0].observation[wz_index] == pytest.approx(expected / command_obs.WZ_SCALE_RADPS)
        assert seen[1].observation[wz_index] == pytest.approx(wz / command_obs.WZ_SCALE_RADPS)
        assert held.command.wz_radps == wz  # the reference follows the command as asked


# ---------------------------------------------------------------------------------------
# on the emulator
# ---------------------------------------------------------------------------------------
def _writes(record):
    frames = [json.loads(line) for line in record.read_text().splitlines()]
    return [f for f in frames if f["mode"] in protocol.WRITE_MODES]


@pytest.mark.realtime
def test_a_command_policy_walks_on_the_kinematic_robot_without_torch(tmp_path, blocked_env):  # noqa: F811
    policy = write_policy(tmp_path / "p.npz")
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    try:
        result = run_cli(
            "deploy", "--policy", str(policy), "--vx", "0.1", "--yaw-rate", "0.3",
            "--duration", "1", "--port", path, "--ramp", "0.2", "--settle", "0.2",
            "--link-timeout", "0.3", env=blocked_env,
        )  # fmt: skip
    finally:
        stop_process(proc)
    assert result.returncode == 0, result.stdout + result.stderr
    # 1 s = 7 half cycles = 53 samples, and two ramps of 10
    assert "7 half cycles, 73 samples every 20 ms with ramps of 10" in result.stdout
    assert "sent 73/73 samples" in result.stdout
    assert "policy decided 7 half cycles" in result.stdout
    assert "the robot confirmed" in result.stdout
    writes = _writes(record)
    assert [w["address"] for w in writes].count(registers.LEG_POS) == 73
    assert [w["address"] for w in writes][-5:] == STOP_AND_STAND


def _nan_later_policy(path):
    """A valid file whose first decision is finite and whose second is not: no hidden
    layer, the observation mean the first observation (vx 0.1, level IMU, phase 0), variance
    0 and epsilon 1e-300, so every entry that moves from it scales past float32 (inf), and
    0 * inf is NaN: at the second half cycle the phase has moved."""
    meta = command_metadata(
        network={"hidden_layers": 0, "activation": "tanh"},
        normalization={"enabled": True, "epsilon": 1e-300, "clip_obs": 1e300},
    )
    n_obs = len(meta["observation"]["fields"])
    mean = np.zeros(n_obs)
    mean[0], mean[8] = 0.5, 1.0  # vx 0.1 / 0.2, cos of phase 0
    weight = np.zeros((9, n_obs), np.float32)
    return write_policy(
        path, meta, hidden=0, action_weight=weight, obs_mean=mean, obs_var=np.zeros(n_obs)
    )


@pytest.mark.realtime
def test_a_nan_action_mid_run_stops_and_stands(tmp_path):
    policy = _nan_later_policy(tmp_path / "nan.npz")
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    try:
        result = deploy(
            policy, "--vx", "0.1", "--duration", "2", "--ramp", "0.2", "--settle", "0.2",
            "--link-timeout", "0.3", port=path,
        )  # fmt: skip
    finally:
        stop_process(proc)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "the policy's action is not finite" in result.stderr
    assert "stop and stand sent" in result.stderr and "Traceback" not in result.stderr
    addresses = [w["address"] for w in _writes(record)]
    # the ramp in (10) and the first half cycle (8), nothing of the second decision
    assert addresses.count(registers.LEG_POS) == 10 + 8
    assert addresses[-5:] == STOP_AND_STAND


@pytest.mark.realtime
def test_ctrl_c_stops_and_stands(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    from conftest import REPO

    policy = write_policy(tmp_path / "p.npz")
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    try:
        args = [sys.executable, "-m", "dogzilla_gait", "deploy", "--policy", str(policy),
                "--vx", "0.1", "--duration", "20", "--port", path, "--ramp", "0.2",
                "--settle", "0.2", "--link-timeout", "0.3"]  # fmt: skip
        dep = subprocess.Popen(args, cwd=str(REPO), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)  # fmt: skip
        end = time.monotonic() + 30
        while time.monotonic() < end:
            text = record.read_text() if record.exists() else ""
            if text.count(f'"address": {registers.LEG_POS},') >= 30:
                break
            time.sleep(0.05)
        dep.send_signal(signal.SIGINT)
        out, err = dep.communicate(timeout=30)
    finally:
        stop_process(proc)
    assert dep.returncode == 128 + signal.SIGINT, out + err
    assert "stopped by SIGINT" in err and "Traceback" not in err
    assert [w["address"] for w in _writes(record)][-5:] == STOP_AND_STAND


@pytest.mark.realtime
def test_a_command_policy_walks_the_simulated_robot_and_ends_standing(tmp_path):
    pytest.importorskip("mujoco")
    policy = write_policy(tmp_path / "p.npz")
    for attempt in range(3):  # a busy machine skips simulated time: walk again
        log = tmp_path / f"sim-{attempt}.json"
        proc, path = start_emulator("--sim", "--sim-log", str(log))
        try:
            result = deploy(
                policy, "--vx", "0.1", "--duration", "2", "--ramp", "0.5", "--settle", "0.3",
                "--link-timeout", "0.2", port=path,
            )  # fmt: skip
        finally:
            code, _, err = stop_process(proc)
        assert code == 0, err
        summary = json.loads(log.read_text())
        if summary["skipped_commanded_s"] == 0:
            break
    else:
        pytest.fail("the emulator skipped simulated time in 3 walks: not judged")
    assert result.returncode == 0, result.stdout + result.stderr
    # 2 s = 13 half cycles = 98 samples, and two ramps of 25
    assert "sent 148/148 samples" in result.stdout
    assert summary["commands"]["feet"] == 148  # every sample arrived
    assert "the robot confirmed" in result.stdout  # stopped, standing, feet at rest
    assert summary["falls"] == 0 and not summary["fallen"]
