"""The command gait's half cycles: safe for any action over the command box, the table's rows
reproduced, and the observation built from readings as the table says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dogzilla_gait.errors import ParameterError
from dogzilla_gait.policies import command_gait as cg
from dogzilla_gait.policies import command_obs
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM, joint_angles_all, leg_frame_to_body
from dogzilla_gait.policies.servo_speed import (
    joint_step_limit_rad,
    joint_steps,
    max_cycle_joint_step_rad,
)
from dogzilla_gait.policies.steer import Twist, leg_strokes

BOX = np.array([[-0.15, 0.30], [-0.10, 0.10], [-1.5, 1.5]])
HEADROOM = 0.85  # the steering tables' share of the servo speed within a cycle
CHANGE_MARGIN = 0.95  # deploy's share for the step across a change of gait
LIMIT_RAD = float(joint_step_limit_rad(cg.SAMPLE_PERIOD_S))


def _commands(rng, n):
    """Random commands in the box, a third of them at its corners."""
    out = []
    for i in range(n):
        if i % 3 == 0:
            out.append(Twist(*(float(rng.choice(b)) for b in BOX)))
        else:
            out.append(Twist(*(float(v) for v in rng.uniform(BOX[:, 0], BOX[:, 1]))))
    return out


def _stream(commands, actions):
    """The gaits and the streamed feet ``(n, 4, 3)`` of a run of half cycles, one command
    per half cycle."""
    gaits, feet, previous = [], [], None
    for h, (command, action) in enumerate(zip(commands, actions)):
        previous = cg.half_cycle_gait(command, action, previous, h)
        gaits.append(previous)
        feet.append(cg.half_cycle_feet(previous, cg.half_cycle_ticks(h))[0])
    return gaits, np.concatenate(feet)


def _joint_step_share(before, after, half):
    """The largest joint step from ``before``'s last sample ahead of half cycle ``half`` to
    ``after``'s first sample of it, over the servo limit (full IK of generated feet)."""
    first = int(cg.half_cycle_ticks(half)[0])
    feet = np.concatenate([
        cg.half_cycle_feet(before, np.array([first - 1]))[0],
        cg.half_cycle_feet(after, np.array([first]))[0],
    ])  # fmt: skip
    return float(joint_steps(joint_angles_all(leg_frame_to_body(feet)))[0].max()) / LIMIT_RAD


@pytest.mark.parametrize("switching", [False, True], ids=["one-command", "a-command-a-half"])
def test_every_action_passes_leg_limit_and_servo_speed_over_the_box(switching):
    rng = np.random.default_rng(0)
    worst_within, worst_stream = 0.0, 0.0
    for i in range(90):
        commands = _commands(rng, 12) if switching else _commands(rng, 1) * 12
        shape = (12, cg.ACTION_SIZE)
        actions = rng.uniform(-1, 1, shape) if i % 2 else rng.choice([-1.0, 1.0], shape)
        gaits, feet = _stream(commands, actions)
        for axis in range(3):
            assert feet[..., axis].min() >= LEG_LIMIT_MM[axis, 0] - 1e-9
            assert feet[..., axis].max() <= LEG_LIMIT_MM[axis, 1] + 1e-9
        for gait in gaits:
            step = max_cycle_joint_step_rad(
                gait.params, cg.SAMPLE_PERIOD_S, strokes=gait.leg_strokes
            )
            worst_within = max(worst_within, step / LIMIT_RAD)
        q, reachable = joint_angles_all(leg_frame_to_body(feet), return_mask=True)
        assert reachable.all()
        # from the first half cycle's last sample on: every change between half cycles
        first = len(cg.half_cycle_ticks(0)) - 1
        worst_stream = max(worst_stream, float(joint_steps(q)[first:].max()) / LIMIT_RAD)
    assert worst_within <= HEADROOM
    assert worst_stream <= cg.BOUNDARY_SHARE + 1e-9 < CHANGE_MARGIN


def test_step_height_caps_hold_between_the_nodes():
    rng = np.random.default_rng(1)
    for _ in range(200):
        dy = rng.uniform(0, cg.DY_MAX_MM)
        dx = rng.uniform(0, float(cg.stroke_x_limit_mm(np.array(dy))))
        strokes = np.tile([dx, dy], (4, 1)) * rng.choice([-1, 1], (4, 2))
        gait = cg.safe_gait(strokes, 99.0)
        step = max_cycle_joint_step_rad(gait.params, cg.SAMPLE_PERIOD_S, strokes=gait.leg_strokes)
        assert step / LIMIT_RAD <= HEADROOM


def test_the_half_cycles_tile_the_sample_schedule():
    ticks = np.concatenate([cg.half_cycle_ticks(h) for h in range(10)])
    np.testing.assert_array_equal(ticks, np.arange(len(ticks)))
    assert [len(cg.half_cycle_ticks(h)) for h in range(4)] == [8, 7, 8, 7]  # 0.15 s / 20 ms


def test_a_zero_correction_walks_the_nominal_strokes_of_the_command():
    command = Twist(0.1, 0.03, 0.4)
    gait = cg.half_cycle_gait(command, cg.row_action(command, _row(1.0, 1.0, 1.0, 12.0)))
    expected = leg_strokes(gait.params, command)
    for got, want in zip(gait.leg_strokes, expected):
        np.testing.assert_allclose(got, want, atol=1e-6)


def _row(gx, gy, gw, zm):
    return {"gain_vx": gx, "gain_vy": gy, "gain_wz": gw, "zm_mm": zm, "beta": 0.6, "period_s": 0.3}


@pytest.mark.parametrize(
    "command, gains",
    [
        (Twist(0.2, 0.0, 0.0), (0.85, 1.0, 1.0)),
        (Twist(-0.1, 0.05, -0.75), (1.3, 0.8, 1.2)),
        (Twist(0.0, -0.08, 1.0), (1.0, 1.25, 0.7)),
    ],
)
def test_a_table_row_becomes_the_action_that_walks_its_strokes(command, gains):
    row = _row(*gains, 11.0)
    gait = cg.half_cycle_gait(command, cg.row_action(command, row))
    params = GaitParams(
        xs_mm=0.0,
        xg_mm=0.0,
        zm_mm=11.0,
        beta=0.6,
        period_s=0.3,
        shape="ellipse",
        phase_order="trot",
    )
    scaled = Twist(
        command.vx_mps * gains[0], command.vy_mps * gains[1], command.wz_radps * gains[2]
    )
    expected = leg_strokes(params, scaled)
    for got, want in zip(gait.leg_strokes, expected):
        np.testing.assert_allclose(got, want, atol=1e-4)
    assert gait.zm_mm == pytest.approx(11.0)


def test_a_row_of_another_timing_is_refused():
    from dogzilla_gait.errors import ParameterError

    with pytest.raises(ParameterError, match="period_s"):
        cg.row_action(Twist(0.1), {**_row(1, 1, 1, 10), "period_s": 0.4})


def test_a_change_the_servos_follow_is_taken_at_once():
    # turning in place, then forward: a 4 mm-per-half-cycle slew would need 9 half cycles
    # for the 36 mm stroke of 0.2 m/s; the boundary allows the change within 3
    turn, forward, zero = Twist(0.0, 0.0, 0.75), Twist(0.2, 0.0, 0.0), np.zeros(cg.ACTION_SIZE)
    gait = cg.half_cycle_gait(turn, zero)
    goal = cg.half_cycle_gait(forward, zero)
    for half in range(1, 4):
        previous, gait = gait, cg.half_cycle_gait(forward, zero, gait, half)
        assert _joint_step_share(previous, gait, half) <= cg.BOUNDARY_SHARE + 1e-9
    np.testing.assert_allclose(gait.strokes_mm, goal.strokes_mm)


def test_a_change_the_servos_cannot_follow_is_scaled_into_the_boundary():
    fast, back = Twist(0.3, -0.1, -1.5), Twist(-0.15, 0.1, 1.5)
    previous = cg.half_cycle_gait(fast, np.ones(cg.ACTION_SIZE))
    asked = cg.half_cycle_gait(back, -np.ones(cg.ACTION_SIZE))
    assert _joint_step_share(previous, asked, 1) > 1.0  # the asked change would trip the stop
    gait = cg.half_cycle_gait(back, -np.ones(cg.ACTION_SIZE), previous, 1)
    assert 0.5 * cg.BOUNDARY_SHARE < _joint_step_share(previous, gait, 1)
    assert _joint_step_share(previous, gait, 1) <= cg.BOUNDARY_SHARE + 1e-9
    moved = np.abs(gait.strokes_mm - previous.strokes_mm).max()
    assert 0 < moved < np.abs(asked.strokes_mm - previous.strokes_mm).max()


def test_a_change_needs_the_half_cycle_it_runs_in():
    command, action = Twist(0.1, 0.0, 0.0), np.zeros(cg.ACTION_SIZE)
    with pytest.raises(ParameterError, match="half cycle's index"):
        cg.half_cycle_gait(command, action, cg.half_cycle_gait(command, action))


def test_the_observation_follows_its_table():
    obs = command_obs.command_observation(
        (0.2, -0.05, 0.5), (5.0, -10.0, 179.0), -179.0, 170.0, 0.15, 0.25, np.full(9, 0.5), 0.06
    )
    assert obs.shape == (19,)
    assert obs[:3] == pytest.approx([1.0, -0.5, 0.5])
    assert obs[3:5] == pytest.approx([math.radians(5) / 0.5, math.radians(-10) / 0.5], rel=1e-6)
    assert obs[5] == pytest.approx(math.radians(-2.0) / 0.15 / 2.0, rel=1e-5)  # 179 -> 181 wraps
    assert obs[6] == pytest.approx(math.radians(-9.0) / 0.5, rel=1e-5)
    assert obs[7:9] == pytest.approx([1.0, 0.0], abs=1e-6)
    assert obs[9] == pytest.approx(0.6)
    assert obs[10:] == pytest.approx(np.full(9, 0.5))
    assert len(command_obs.observation_layout(cg.ACTION_NAMES)) == 19
