"""The servo-speed limit shared by deploy and the search, against hand-computed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dogzilla_gait.deploy.replay.plan import check_plan, plan_replay
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.servo_speed import (
    joint_step_excess,
    joint_step_limit_rad,
    joint_steps,
    max_cycle_joint_step_rad,
)

# A flat trot (no lift) whose swing carries the foot from x = -30 to +30 mm at z = 100 mm
# in the second quarter of the transfer (thesis eq. 29). beta = 0.5, T = 0.32 s: the
# transfer lasts 0.16 s, the carry 40 ms, so the foot moves 1.5 mm/ms, 30 mm per 20 ms.
FLAT_SWING = dict(xs_mm=-30.0, xg_mm=30.0, zn_mm=100.0, zm_mm=0.0, beta=0.5, phase_order="trot")


def test_the_limit_is_sixty_degrees_per_tenth_of_a_second():
    # 0.1 s per 60 deg (Yahboom servo spec): 12 deg in 20 ms, 20.4 deg in 34 ms.
    assert math.degrees(float(joint_step_limit_rad(0.020))) == pytest.approx(12.0)
    assert math.degrees(float(joint_step_limit_rad(0.034))) == pytest.approx(20.4)


def test_joint_steps_of_a_hand_made_trajectory():
    q = np.zeros((3, 4, 3))
    q[1, 2, 1] = 0.1
    q[2, 2, 1] = -0.05  # back by 0.15 rad
    q[2, 0, 2] = 0.3
    steps = joint_steps(q)
    assert steps.shape == (2, 4, 3)
    assert steps[0, 2, 1] == pytest.approx(0.1)
    assert steps[1, 2, 1] == pytest.approx(0.15)
    assert steps[1, 0, 2] == pytest.approx(0.3)
    assert steps.sum() == pytest.approx(0.55)


L2_MM, L3_MM = 60.0, 75.0  # thigh and calf, thesis table 9


def hand_leg_angles(x_mm, z_mm):
    """Thigh and calf angles (rad) of a foot x mm ahead of and z mm below the thigh joint,
    in the leg's plane (y = 0, shoulder at zero), knee back: the calf bends by the
    exterior angle of the knee, the thigh points at the foot less the angle between thigh
    and hip-foot line (both from the law of cosines of the triangle L2, L3, r)."""
    r_sq = x_mm**2 + z_mm**2
    r = np.sqrt(r_sq)
    knee_interior = np.arccos((L2_MM**2 + L3_MM**2 - r_sq) / (2 * L2_MM * L3_MM))
    at_hip = np.arccos((L2_MM**2 + r_sq - L3_MM**2) / (2 * L2_MM * r))
    return np.arctan2(x_mm, z_mm) - at_hip, np.pi - knee_interior


def hand_worst_carry_step(move_mm):
    """The largest thigh or calf turn while the foot moves ``move_mm`` along the carry
    (x from -30 to +30 mm at z = 100 mm), over every start point of the step."""
    x0 = np.linspace(-30.0, 30.0 - move_mm, 20001)
    thigh0, calf0 = hand_leg_angles(x0, 100.0)
    thigh1, calf1 = hand_leg_angles(x0 + move_mm, 100.0)
    return float(max(np.abs(thigh1 - thigh0).max(), np.abs(calf1 - calf0).max()))


def test_a_swing_faster_than_the_servos_is_over_the_limit():
    """In 20 ms the carry moves the foot 30 mm: the worst 30 mm of it turns a joint
    20.2 deg by hand, well over 12 deg."""
    params = GaitParams(period_s=0.32, **FLAT_SWING)
    hand_rad = hand_worst_carry_step(30.0)
    assert math.degrees(hand_rad) > 12.0
    worst = max_cycle_joint_step_rad(params, 0.020)
    # the code samples the phase every 2.5 ms, so it may find slightly less than the worst
    assert 0.97 * hand_rad <= worst <= hand_rad + 1e-9
    assert joint_step_excess(params, 0.020) == pytest.approx(worst / math.radians(12.0) - 1.0)
    # deploy refuses the same gait with the same limit
    problems = check_plan(plan_replay(params, 0.020, cycles=2))
    assert any("would turn" in p for p in problems)


def test_the_same_swing_four_times_slower_is_sent():
    """T = 1.28 s: 7.5 mm of carry per 20 ms, at most a few degrees by hand."""
    params = GaitParams(period_s=1.28, **FLAT_SWING)
    hand_rad = hand_worst_carry_step(7.5)
    assert math.degrees(hand_rad) < 12.0
    assert 0.97 * hand_rad <= max_cycle_joint_step_rad(params, 0.020) <= hand_rad + 1e-9
    assert joint_step_excess(params, 0.020) == 0.0
    assert check_plan(plan_replay(params, 0.020, cycles=2)) == []


def test_a_denser_stream_does_not_rescue_a_swing_faster_than_the_servo():
    """10 ms samples: 15 mm of carry per step, still over the 6 deg the servo turns in
    10 ms by hand."""
    params = GaitParams(period_s=0.32, **FLAT_SWING)
    hand_rad = hand_worst_carry_step(15.0)
    assert math.degrees(hand_rad) > 6.0
    assert joint_step_excess(params, 0.010) >= 0.97 * hand_rad / math.radians(6.0) - 1.0
