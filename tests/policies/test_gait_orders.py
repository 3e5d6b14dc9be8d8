"""The trot phase order and the short periods, against numbers typed out here.

A trot moves the diagonal pairs FL+RR and FR+RL half a cycle apart (not in the thesis,
whose eqs. 24-27 move one leg at a time); every foot is still on the ground for β·T and
transfers for (1 - β)·T, so the tables below follow from those two facts alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dogzilla_gait.errors import ParameterError
from dogzilla_gait.policies.gait import (
    GaitParams,
    check_samples_per_cycle,
    foot_trajectory,
    joint_trajectory,
    leg_frame_targets,
    lift_phases,
)
from dogzilla_gait.policies.gait_file import GaitFile, gait_file_from_dict
from dogzilla_gait.policies.gait_theory import (
    longitudinal_stability_margin,
    support_indicators,
    trot_phases,
)
from dogzilla_gait.policies.kinematics import (
    foot_positions,
    leg_frame_to_body,
    within_joint_limits,
)
from tests.policies.strategies import gait_params

FL, FR, RL, RR = range(4)
# Body frame of the leg-frame origins (thesis table 9): L = 150 mm between front and rear
# shoulders, W = 45 mm between left and right, plus the 31.6 mm shoulder-to-thigh offset.
A_M = 0.150 / 2
B_M = 0.045 / 2 + 0.0316

TROT = GaitParams(
    xs_mm=-20, xg_mm=20, zn_mm=105, zm_mm=15, beta=0.5, period_s=0.8, phase_order="trot"
)


# ---------------------------------------------------------------------------------------
# Phases and support indicators, by hand
# ---------------------------------------------------------------------------------------
# 1 = on the ground at sample k of N = 8, LEGS order FL, FR, RL, RR.
TROT_B050_N8 = [
    [1, 0, 0, 1],
    [1, 0, 0, 1],
    [1, 0, 0, 1],
    [1, 0, 0, 1],
    [0, 1, 1, 0],
    [0, 1, 1, 0],
    [0, 1, 1, 0],
    [0, 1, 1, 0],
]
# β = 0.75: a pair lands at 0 (FL, RR) or 4 (FR, RL) and stays down 6 of the 8 samples.
TROT_B075_N8 = [
    [1, 1, 1, 1],
    [1, 1, 1, 1],
    [1, 0, 0, 1],
    [1, 0, 0, 1],
    [1, 1, 1, 1],
    [1, 1, 1, 1],
    [0, 1, 1, 0],
    [0, 1, 1, 0],
]


@pytest.mark.parametrize("beta, table", [(0.5, TROT_B050_N8), (0.75, TROT_B075_N8)])
def test_trot_contacts_by_hand(beta, table):
    p = TROT.replace(beta=beta)
    t = np.arange(8) * p.period_s / 8
    _, contacts = leg_frame_targets(p, t)
    np.testing.assert_array_equal(contacts, np.array(table, dtype=bool))
    indicators = support_indicators(beta, 8, phases=trot_phases(beta))
    np.testing.assert_array_equal(indicators, np.array(table, dtype=bool))


@pytest.mark.parametrize("beta", [0.5, 0.6, 0.75, 0.9])
def test_trot_lift_phases_and_pairs(beta):
    p = TROT.replace(beta=beta)
    # touch-down at 0 (FL, RR) and 1/2 (FR, RL), lift-off β later
    expected = [beta % 1, (beta + 0.5) % 1, (beta + 0.5) % 1, beta % 1]
    np.testing.assert_allclose(lift_phases(p), expected, atol=1e-12)
    t = np.linspace(0, 2 * p.period_s, 333)
    feet, contacts = leg_frame_targets(p, t)
    np.testing.assert_allclose(feet[:, FL], feet[:, RR])
    np.testing.assert_allclose(feet[:, FR], feet[:, RL])
    later, _ = leg_frame_targets(p, t + p.period_s / 2)
    np.testing.assert_allclose(later[:, FR], feet[:, FL], atol=1e-9)
    # each foot stands for β of the cycle
    np.testing.assert_allclose(contacts[:-1].mean(axis=0), beta, atol=2.0 / len(t))


def test_trot_feet_in_support_move_back_at_the_body_speed():
    """Eq. 13 for the trot: the supporting foot travels Rx in β·T, so v = Rx / (β·T)."""
    p = TROT.replace(beta=0.6, period_s=0.5)
    speed_mps = 0.040 / (0.6 * 0.5)
    assert p.kinematic_speed_mps == pytest.approx(speed_mps)
    dt = 1e-4
    t = np.arange(0, p.period_s, dt)
    feet, contacts = leg_frame_targets(p, t)
    vx = np.diff(feet[..., 0], axis=0) / dt / 1000.0
    both = contacts[1:] & contacts[:-1]
    np.testing.assert_allclose(vx[both], -speed_mps, rtol=1e-6)


# ---------------------------------------------------------------------------------------
# Stability margin of the trot (no thesis equation: computed, then checked two ways)
# ---------------------------------------------------------------------------------------
def test_trot_lsm_by_hand():
    # β = 1/2: a pair stands alone for its whole stance, feet from x = +20 to -20 mm on
    # lines through the hips; the diagonal FL-RR through (±a + x, ±b) misses the centre
    # by |x|·b / √(a² + b²), worst at |x| = 20 mm.
    expected = -0.020 * B_M / math.hypot(A_M, B_M)
    assert TROT.theoretical_lsm_m == pytest.approx(expected, rel=1e-9)
    # β = 3/4: alone from 1/4 to 1/2 cycle after touch-down, x from 20 - 40/3 to
    # 20 - 80/3 mm; the worst is |x| = 20/3 mm.
    expected = -(20.0 / 3.0) / 1000.0 * B_M / math.hypot(A_M, B_M)
    assert TROT.replace(beta=0.75).theoretical_lsm_m == pytest.approx(expected, rel=1e-9)


@st.composite
def trot_params(draw):
    xs = draw(st.floats(-35, 5))
    return GaitParams(
        xs_mm=xs,
        xg_mm=draw(st.floats(xs, 35)),
        ys_mm=draw(st.floats(-18, 18)),
        yg_mm=draw(st.floats(-18, 18)),
        beta=draw(st.floats(0.5, 0.95)),
        period_s=1.0,
        phase_order="trot",
    )


@settings(max_examples=40, deadline=None)
@given(p=trot_params())
def test_trot_lsm_is_the_minimum_over_the_ideal_cycle(p):
    """The closed form against the polygon code on the sampled ideal trajectory."""
    t = np.linspace(0, p.period_s, 4001)[:-1]
    feet_mm, contacts = leg_frame_targets(p, t)
    feet = leg_frame_to_body(feet_mm)
    lsm = longitudinal_stability_margin(np.zeros(2), feet[..., :2], contacts)
    assert p.theoretical_lsm_m <= 0.0
    # Sampling can only miss the worst instant by one sample of foot travel.
    path_m = math.hypot(p.xg_mm - p.xs_mm, p.yg_mm - p.ys_mm) / 1000.0
    step_m = path_m / (p.beta * len(t)) + 1e-9
    assert np.min(lsm) == pytest.approx(p.theoretical_lsm_m, abs=step_m)


# ---------------------------------------------------------------------------------------
# Limits of the new fields
# ---------------------------------------------------------------------------------------
def test_phase_order_and_period_limits_are_named():
    with pytest.raises(ParameterError, match="phase_order"):
        GaitParams(phase_order="gallop")
    with pytest.raises(ParameterError, match="continuous"):
        GaitParams(phase_order="trot", gait="discontinuous", beta=0.85)
    # 8 samples of the fastest (20 ms) sample period
    GaitParams(period_s=0.16)
    with pytest.raises(ParameterError, match="period_s"):
        GaitParams(period_s=0.159)


def test_samples_per_cycle_follow_the_sample_period():
    check_samples_per_cycle(GaitParams(period_s=0.272), 0.034)  # 8 x 34 ms
    with pytest.raises(ParameterError, match="at least 8") as info:
        check_samples_per_cycle(GaitParams(period_s=0.2), 0.034)
    assert "0.272" in info.value.fix
    check_samples_per_cycle(GaitParams(period_s=0.2), 0.025)


def test_gait_file_checks_every_row_against_its_sample_period():
    fast = GaitParams(period_s=0.2, phase_order="trot", beta=0.5)
    doc = GaitFile(params=GaitParams(), sample_period_s=0.02, per_speed=((0.2, fast),)).to_dict()
    back = gait_file_from_dict(doc)
    assert back.per_speed[0][1].phase_order == "trot"
    doc["sample_period_s"] = 0.034
    with pytest.raises(ParameterError, match=r"per_speed row 0\.2 m/s.*at least 8"):
        gait_file_from_dict(doc)
    old = GaitFile(params=GaitParams()).to_dict()
    del old["phase_order"]  # files written before the field walk
    assert gait_file_from_dict(old).params.phase_order == "walk"


# ---------------------------------------------------------------------------------------
# IK of every sample inside the joint limits, any valid parameters
# ---------------------------------------------------------------------------------------
def any_params():
    """Any valid gait, the trot and 8 x 20 ms periods included."""
    return gait_params(min_period_s=0.16, phase_orders=("walk", "trot"))


@settings(max_examples=150, deadline=None)
@given(p=any_params(), samples=st.integers(8, 400))
def test_every_sample_has_ik_inside_the_joint_limits(p, samples):
    dt = p.period_s / samples
    check_samples_per_cycle(p, dt)
    q, contacts = joint_trajectory(p, dt)
    assert q.shape == (samples, 4, 3) and contacts.shape == (samples, 4)
    assert np.all(within_joint_limits(q))
    feet, _ = foot_trajectory(p, dt)
    np.testing.assert_allclose(foot_positions(q), feet, atol=1e-9)
