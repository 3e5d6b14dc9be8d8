"""Planning a replay (pure): ramps, limit checks, the stance read back after the stand."""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait.deploy.plan import (
    PHASE_GAIT,
    ReplayPlan,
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
