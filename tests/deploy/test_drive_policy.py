"""``dogzilla-gait drive --policy``: the keys set a command policy's command; through a
pseudo-terminal into the emulator (kinematic, and MuJoCo through ``--sim``).

The policies are written by hand: a network of no hidden layer and zero weights, whose
action is 0 (each leg walks the command's own stroke, step height 10.5 mm), or the file
of ``test_command_policy_deploy`` whose second action is NaN; the walked path is the
simulator's, so its signs are MuJoCo's, not the command code's.
"""

from __future__ import annotations

import json
import signal
import termios

import numpy as np
import pytest
from test_command_policy_deploy import (
    BOX,
    command_metadata,
    residual_policy,
    write_policy,
)
from test_deploy_cli import blocked_env, run_cli  # noqa: F401
from test_drive import STOP_AND_STAND, drive_with_keys, write_table

from dogzilla_gait.deploy.command_loop.drive import KeyCommands, command_levels
from dogzilla_gait.deploy.commands.drive import which_drive
from dogzilla_gait.deploy.wire import registers
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.steer import Twist

WALK_TRIES = 3


def zero_policy(path):
    """A command policy whose action is 0 whatever it observes."""
    meta = command_metadata(network={"hidden_layers": 0, "activation": "tanh"})
    n_obs = len(meta["observation"]["fields"])
    return write_policy(path, meta, hidden=0, action_weight=np.zeros((9, n_obs), np.float32))


# ---------------------------------------------------------------------------------------
# pure parts
# ---------------------------------------------------------------------------------------
def test_an_axis_steps_through_the_grid_spacing_and_the_box_ends():
    assert command_levels(-0.15, 0.30, 0.1) == pytest.approx([-0.15, -0.1, 0.0, 0.1, 0.2, 0.3])
    assert command_levels(-1.5, 1.5, 0.75) == pytest.approx([-1.5, -0.75, 0.0, 0.75, 1.5])
    assert command_levels(-0.12, 0.12, 0.1) == pytest.approx([-0.12, -0.1, 0.0, 0.1, 0.12])


def test_the_keys_step_the_command_inside_the_box():
    keys = KeyCommands(BOX)
    assert keys.command(0) == Twist(0, 0, 0)
    for key in "www":
        keys.press(key)
    assert keys.twist.vx_mps == pytest.approx(0.3) and keys.note == ""
    keys.press("up")  # the box's end: held there, said
    assert keys.twist.vx_mps == pytest.approx(0.3) and keys.note == "edge of the command box"
    for key in ("a", "left", "z", "d"):
        keys.press(key)
    assert keys.twist.wz_radps == pytest.approx(0.75) and keys.twist.vy_mps == pytest.approx(0.1)
    keys.press(" ")  # space: the zero command, still walking (marking time)
    assert keys.command(7) == Twist(0, 0, 0)
    for key in ("s", "down", "down", "right", "c"):
        keys.press(key)
    assert keys.twist == Twist(-0.15, -0.1, -0.75)
    assert keys.press("\x03") == "interrupt" and keys.command(8) is not None
    assert keys.press("q") == "quit" and keys.command(9) is None  # the commands end: ramp out
    assert len(keys.reachable()) == 6 * 3 * 5


def test_exactly_one_of_a_table_and_a_policy():
    assert which_drive("t.json", "", "") == "t.json" == which_drive("", "t.json", "")
    assert which_drive("", "", "p.npz") == ""
    for args, text in (
        (("", "t.json", "p.npz"), "--table t.json and --policy p.npz are exclusive"),
        (("t.json", "", "p.npz"), "are exclusive"),
        (("", "", ""), "drive needs a steering table or a command policy"),
        (("a.json", "b.json", ""), "two tables"),
    ):
        with pytest.raises(ConfigError, match=text):
            which_drive(*args)


# ---------------------------------------------------------------------------------------
# refused before the port opens: one line
# ---------------------------------------------------------------------------------------
def _one_line_error(result, expected):
    assert result.returncode == 2, result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 2 and expected in lines[0], result.stderr
    assert lines[0].startswith("dogzilla-gait: error: ") and lines[1].startswith("  fix: ")


def test_a_policy_that_is_no_command_policy_is_one_line(tmp_path, emulator):
    result = run_cli(
        "drive", "--port", emulator.path, "--policy", str(residual_policy(tmp_path / "r.npz"))
    )
    _one_line_error(result, "acts every control_tick, not every half cycle")
    assert emulator.received == []


def test_a_table_with_a_policy_is_refused(tmp_path, emulator):
    table, policy = write_table(tmp_path / "table.json"), zero_policy(tmp_path / "p.npz")
    for args in (["--table", str(table)], [str(table)]):
        result = run_cli("drive", "--port", emulator.path, *args, "--policy", str(policy))
        _one_line_error(result, "are exclusive: drive steers one")
    _one_line_error(run_cli("drive", "--port", emulator.path), "needs a steering table or")
    assert emulator.received == []


def test_the_policy_drive_refuses_what_the_policy_cannot_run(tmp_path, emulator):
    policy = str(zero_policy(tmp_path / "p.npz"))
    cases = (
        (["--period", "0.03"], "--period 0.03: the command policy streams at 0.02 s"),
        ([], "drive reads keys from a terminal"),  # stdin is no terminal here
    )
    for extra, expected in cases:
        _one_line_error(
            run_cli("drive", "--port", emulator.path, "--policy", policy, *extra), expected
        )
    off_zero = write_policy(
        tmp_path / "o.npz", command_metadata(command_box=[[0.05, 0.3], *BOX[1:]])
    )
    result = run_cli("drive", "--port", emulator.path, "--policy", str(off_zero))
    _one_line_error(result, "vx box [0.05, 0.3] does not hold 0")
    assert emulator.received == []


# ---------------------------------------------------------------------------------------
# through a terminal into the emulator
# ---------------------------------------------------------------------------------------
@pytest.mark.realtime
def test_q_ramps_out_stops_and_stands_without_torch(tmp_path, blocked_env):  # noqa: F811
    policy = zero_policy(tmp_path / "p.npz")
    code, text, err, writes, lflag = drive_with_keys(
        tmp_path, (("w", 1.0), ("q", 0)), what=["--policy", str(policy)], env=blocked_env
    )
    assert code == 0, err
    assert lflag & termios.ICANON and lflag & termios.ECHO  # the terminal restored
    assert "90 commands the keys can set" in text and "the robot confirmed" in text
    assert "command (vx 0.1 m/s" in text  # the status line showed the key's command
    legs = [w for w in writes if w["address"] == registers.LEG_POS]
    sent = int(text.split("sent ")[1].split("/")[0])
    assert len(legs) == sent and "policy decided" in text
    assert [w["address"] for w in writes[-5:]] == STOP_AND_STAND


@pytest.mark.realtime
def test_ctrl_c_stops_and_stands_at_once(tmp_path):
    policy = zero_policy(tmp_path / "p.npz")
    code, _, err, writes, lflag = drive_with_keys(
        tmp_path, (("w", 1.0), ("\x03", 0)), what=["--policy", str(policy)]
    )
    assert code == 130, err
    assert "stopped by SIGINT" in err and "Traceback" not in err
    assert lflag & termios.ISIG
    assert [w["address"] for w in writes[-5:]] == STOP_AND_STAND


@pytest.mark.realtime
def test_sigterm_stops_and_stands(tmp_path):
    policy = zero_policy(tmp_path / "p.npz")
    code, _, err, writes, lflag = drive_with_keys(
        tmp_path,
        (("w", 1.0), (lambda drive: drive.send_signal(signal.SIGTERM), 0)),
        what=["--policy", str(policy)],
    )
    assert code == 128 + signal.SIGTERM, err
    assert "stopped by SIGTERM" in err and "Traceback" not in err
    assert lflag & termios.ICANON and lflag & termios.ECHO  # the terminal restored
    assert [w["address"] for w in writes[-5:]] == STOP_AND_STAND


@pytest.mark.realtime
def test_link_loss_stops_and_stands(tmp_path):
    policy = zero_policy(tmp_path / "p.npz")
    silent = tmp_path / "silent"
    code, _, err, writes, lflag = drive_with_keys(
        tmp_path,
        (("w", 1.0), (lambda drive: silent.write_text(""), 0)),
        ("--silent-file", str(silent)),
        what=["--policy", str(policy)],
    )
    assert code == 2, err
    assert "replay stopped early" in err and "Traceback" not in err
    assert lflag & termios.ICANON and lflag & termios.ECHO
    assert [w["address"] for w in writes[-5:]] == STOP_AND_STAND  # sent, unanswered


def _nan_later_zero_command_policy(path):
    """``test_command_policy_deploy``'s policy whose second action is NaN, its observation
    mean the first observation of the zero command (level IMU, phase 0)."""
    meta = command_metadata(
        network={"hidden_layers": 0, "activation": "tanh"},
        normalization={"enabled": True, "epsilon": 1e-300, "clip_obs": 1e300},
    )
    n_obs = len(meta["observation"]["fields"])
    mean = np.zeros(n_obs)
    mean[8] = 1.0  # cos of phase 0
    weight = np.zeros((9, n_obs), np.float32)
    return write_policy(
        path, meta, hidden=0, action_weight=weight, obs_mean=mean, obs_var=np.zeros(n_obs)
    )


@pytest.mark.realtime
def test_a_nan_action_stops_and_stands(tmp_path):
    """The second decision is NaN: nothing of it is sent."""
    policy = _nan_later_zero_command_policy(tmp_path / "nan.npz")
    code, _, err, writes, _ = drive_with_keys(tmp_path, (), what=["--policy", str(policy)])
    assert code == 2, err
    assert "the policy's action is not finite" in err and "stop and stand sent" in err
    assert "Traceback" not in err
    addresses = [w["address"] for w in writes]
    # the ramp in (0.3 s: 15) and the first half cycle (8), nothing of the second decision
    assert addresses.count(registers.LEG_POS) == 15 + 8
    assert addresses[-5:] == STOP_AND_STAND


def _path_at(summary, t_s):
    """The sim's (x m, y m, unwrapped yaw deg) at simulated time ``t_s`` after the first
    command (the path row nearest it)."""
    rows = np.asarray(summary["path"], dtype=float)
    yaw = np.degrees(np.unwrap(np.radians(rows[:, 3])))
    i = int(np.argmin(np.abs(rows[:, 0] - t_s)))
    return rows[i, 1], rows[i, 2], yaw[i]


@pytest.mark.realtime
def test_the_keys_walk_the_policy_forward_then_turn_it_left(tmp_path):
    """``w`` (vx 0.1 m/s) for 3 s, then ``a`` (and a yaw rate of 0.75 rad/s) for 3 s, then
    ``q``, into MuJoCo: the base moves along its heading, then turns counter-clockwise
    seen from above (MuJoCo's yaw grows), and ends standing."""
    pytest.importorskip("mujoco")
    policy = zero_policy(tmp_path / "p.npz")
    for attempt in range(WALK_TRIES):
        folder = tmp_path / f"try-{attempt}"
        log = folder / "sim.json"
        code, text, err, writes, _ = drive_with_keys(
            folder, (("w", 3.0), ("a", 3.0), ("q", 0)), ("--sim", "--sim-log", str(log)),
            ("--link-timeout", "1.0"), what=["--policy", str(policy)],
        )  # fmt: skip
        if code == 2 and "replay stopped early: " in err:
            continue  # a busy machine starved the simulator of the cores: drive again
        assert code == 0, err
        summary = json.loads(log.read_text())
        if summary["skipped_commanded_s"] == 0:
            break
    else:
        pytest.fail(
            f"the emulator skipped simulated time or went silent in {WALK_TRIES} drives: not judged"
        )
    # the key presses are 3 s apart from about 0.2 s after the first command on
    x0, y0, yaw0 = _path_at(summary, 1.0)  # past the ramp in and the slew to vx 0.1
    x1, y1, yaw1 = _path_at(summary, 3.0)  # before ``a``
    heading = np.radians(yaw0)
    forward = (x1 - x0) * np.cos(heading) + (y1 - y0) * np.sin(heading)
    side = -(x1 - x0) * np.sin(heading) + (y1 - y0) * np.cos(heading)
    turned = _path_at(summary, 6.0)[2] - _path_at(summary, 4.0)[2]
    print(
        f"drive --policy: {forward:.3f} m forward, {side:+.3f} m aside, {yaw1 - yaw0:+.1f} deg "
        f"in 2 s at vx 0.1; {turned:+.1f} deg in 2 s at wz 0.75 rad/s"
    )
    assert forward > 0.05 and abs(side) < 0.03 and abs(yaw1 - yaw0) < 10.0  # 0.10 m, 1 deg
    assert turned > 30.0  # left, as MuJoCo's yaw counts: 80 deg measured (86 asked)
    assert "wz 0.75 rad/s" in text  # the status line showed the turn
    assert summary["falls"] == 0 and not summary["fallen"]
    assert "the robot confirmed" in text
    assert [w["address"] for w in writes[-5:]] == STOP_AND_STAND
