"""Planning a replay (pure): ramps, limit checks, the stance read back after the stand."""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait.deploy.replay.plan import (
    PHASE_GAIT,
    ReplayPlan,
    check_plan,
    measured_stance,
    plan_replay,
    require_safe,
)
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies.gait import GaitParams

PERIOD = 0.034


def small_plan(**kwargs) -> ReplayPlan:
    params = GaitParams(xs_mm=-25.0, xg_mm=25.0, zm_mm=12.0, period_s=1.0)
    options = dict(duration_s=1.5, ramp_s=0.2)
    options.update(kwargs)
    return plan_replay(params, PERIOD, **options)


def test_plan_ramps_from_stance_into_the_gait_and_back():
    plan = small_plan()
    n_ramp = round(0.2 / PERIOD)
    assert plan.n_samples == 2 * n_ramp + round(1.5 / PERIOD)
    np.testing.assert_allclose(plan.feet_mm[0], np.tile([0.0, 0.0, 105.0], (4, 1)))
    np.testing.assert_allclose(plan.feet_mm[-1], np.tile([0.0, 0.0, 105.0], (4, 1)))
    assert list(plan.phase[: n_ramp + 1]) == [0] * n_ramp + [PHASE_GAIT]
    # smoothstep ramp over 6 samples: the first move is 7.4 % of the gait's offset (<= 40 mm)
    assert np.abs(plan.feet_mm[1] - plan.feet_mm[0]).max() < 0.08 * 40
    assert np.abs(plan.feet_mm[-2] - plan.feet_mm[-1]).max() < 0.08 * 40


def test_motor_command_plan_checks_joint_limits():
    plan = small_plan(command="motors")
    require_safe(plan)  # the IK of this gait is inside MOTOR_LIMIT
    assert plan.servo_deg is not None and plan.servo_deg.shape == plan.feet_mm.shape
    servo = plan.servo_deg.copy()
    servo[3, 1, 2] = 70.0  # FR calf beyond 57
    bad = ReplayPlan(plan.params, PERIOD, plan.feet_mm, plan.phase, "motors", servo,
                     plan.reachable)  # fmt: skip
    with pytest.raises(SafetyError, match="sample 3 FR calf = 70.00 deg"):
        require_safe(bad)


def test_measured_stance_is_the_planar_two_link_foot_of_the_reset_pose():
    # vendor reset pose: thigh servo 48 deg, calf 14 deg; calibration: thigh joint -48 deg,
    # knee 90 - 14 = 76 deg; planar two-link leg L2 = 60, L3 = 75 mm
    x = 60 * np.sin(np.radians(-48)) + 75 * np.sin(np.radians(-48 + 76))
    z = 60 * np.cos(np.radians(-48)) + 75 * np.cos(np.radians(-48 + 76))
    feet = measured_stance(np.tile([0.0, 48.0, 14.0], (4, 1)))
    np.testing.assert_allclose(feet, np.tile([x, 0.0, z], (4, 1)), atol=1e-9)
    assert x == pytest.approx(-9.38, abs=0.01) and z == pytest.approx(106.37, abs=0.01)


def test_a_leg_far_from_the_stance_is_refused_by_name():
    servo = np.tile([0.0, 48.0, 14.0], (4, 1))
    servo[2] = [0.0, 48.0, 60.0]  # RL knee folded
    with pytest.raises(SafetyError, match="not standing as expected") as err:
        measured_stance(servo)
    assert "RL foot" in str(err.value) and "FL foot" not in str(err.value)


def test_a_gait_that_jumps_is_refused_with_the_step_named():
    # xs -30 -> xg 30 mm in a quarter of the transfer time (1 - beta) T / 4 = 0.0625 s of a
    # T = 1 s gait: the foot crosses 60 mm in under two 34 ms samples.
    fast = GaitParams(xs_mm=-30.0, xg_mm=30.0, zm_mm=15.0, beta=0.75, period_s=1.0)
    with pytest.raises(SafetyError, match="than the servos can follow|the servo follows") as info:
        require_safe(plan_replay(fast, PERIOD, cycles=1, ramp_s=0.5))
    # 0.1 s per 60 deg: 34 ms allow 60 * 0.34 = 20.4 deg
    assert "the servo follows at most 20.4 deg (0.1 s/60 deg)" in info.value.cause
    slow = fast.replace(period_s=2.0)
    require_safe(plan_replay(slow, PERIOD, cycles=1, ramp_s=0.5))


def test_continuity_is_checked_across_the_ramp():
    # Ramping over one sample makes the second sample jump from the stance into the gait
    # (a front foot 35 mm ahead: its thigh turns 23.2 deg, see the next test).
    thesis = GaitParams(xs_mm=-35.0, xg_mm=35.0, zm_mm=15.0, beta=0.75, period_s=4.0)
    require_safe(plan_replay(thesis, PERIOD, cycles=1, ramp_s=1.0))
    with pytest.raises(SafetyError, match=r"sample 0 -> 1: .* foot moves"):
        require_safe(plan_replay(thesis, PERIOD, cycles=1, ramp_s=PERIOD))


def sagittal_joints_deg(x_mm: float, z_mm: float) -> np.ndarray:
    """Thigh and knee angles of a foot at (x, z) in the leg frame, by hand: planar two-link
    leg, L2 = 60, L3 = 75 mm, knee angle from the law of cosines, thigh from the foot's
    direction less the calf's lean (the forward kinematics x = L2 sin t + L3 sin(t + k),
    z = L2 cos t + L3 cos(t + k) of the stance test)."""
    d2 = x_mm**2 + z_mm**2
    knee = np.arccos((d2 - 60**2 - 75**2) / (2 * 60 * 75))
    thigh = np.arctan2(x_mm, z_mm) - np.arctan2(75 * np.sin(knee), 60 + 75 * np.cos(knee))
    return np.degrees([thigh, knee])


def test_continuity_is_the_servo_speed_bound_on_every_joint_step():
    # The forward step from the stance (0, 0, 105) mm at which a joint turns exactly
    # 0.1 s/60 deg * 34 ms = 20.4 deg, by hand; the check accepts 0.95 of it, refuses 1.05.
    stance = sagittal_joints_deg(0.0, 105.0)
    steps = np.linspace(1.0, 35.0, 3401)
    turn = [np.abs(sagittal_joints_deg(x, 105.0) - stance).max() for x in steps]
    limit_mm = steps[np.searchsorted(turn, 60 / 0.1 * PERIOD)]
    assert 30.0 < limit_mm < 35.0  # 30 mm: thigh 19.4 deg; 35 mm: 23.2 deg
    params = GaitParams(xs_mm=-25.0, xg_mm=25.0, zm_mm=12.0, period_s=2.0)
    base = plan_replay(params, PERIOD, duration_s=0.2, ramp_s=0.0)
    for step_mm, refused in ((0.95 * limit_mm, False), (1.05 * limit_mm, True)):
        feet = np.tile([0.0, 0.0, 105.0], (base.n_samples, 4, 1))
        feet[3:, 0, 0] = step_mm
        plan = ReplayPlan(params, PERIOD, feet, base.phase)
        problems = [p for p in check_plan(plan) if "sample 2 -> 3: FL" in p]
        assert bool(problems) is refused, (step_mm, problems)
