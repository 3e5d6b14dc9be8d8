"""Steering strokes: tangent to the turning circles, implying the commanded twist."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dogzilla_gait.errors import ParameterError
from dogzilla_gait.policies.gait import GaitParams, leg_frame_targets
from dogzilla_gait.policies.kinematics import BODY_LENGTH_M, BODY_WIDTH_M, L1_M
from dogzilla_gait.policies.steer import Twist, implied_twist, leg_strokes, twist_residual_mps

GAIT = GaitParams(xs_mm=-20.0, xg_mm=20.0, zn_mm=105.0, zm_mm=15.0, beta=0.75, period_s=1.0)
# The stroke centres on the ground, written out from the thesis' table 9: hips at
# (+-L/2, +-W/2), the thigh joint L1 outboard, the stroke centred under it (xs + xg = 0).
CENTRES = np.array(
    [
        [BODY_LENGTH_M / 2, BODY_WIDTH_M / 2 + L1_M],
        [BODY_LENGTH_M / 2, -(BODY_WIDTH_M / 2 + L1_M)],
        [-BODY_LENGTH_M / 2, BODY_WIDTH_M / 2 + L1_M],
        [-BODY_LENGTH_M / 2, -(BODY_WIDTH_M / 2 + L1_M)],
    ]
)


def _stroke_vectors(strokes):
    return np.stack([strokes.xg_mm - strokes.xs_mm, strokes.yg_mm - strokes.ys_mm], axis=-1)


def test_in_a_pure_turn_every_stroke_is_tangent_to_the_circle_through_its_foot():
    strokes = leg_strokes(GAIT, Twist(0.0, 0.0, 0.5))
    d = _stroke_vectors(strokes)
    # tangent: perpendicular to the radius from the turning centre (the body origin)
    cos = np.sum(d * CENTRES, axis=1) / (
        np.linalg.norm(d, axis=1) * np.linalg.norm(CENTRES, axis=1)
    )
    assert np.all(np.abs(cos) < 1e-12)
    # length: w * |r| * beta * T (thesis eq. 13: one stroke while the body moves beta T)
    expected_mm = 0.5 * np.linalg.norm(CENTRES, axis=1) * GAIT.beta * GAIT.period_s * 1000
    assert np.allclose(np.linalg.norm(d, axis=1), expected_mm, rtol=1e-12)
    # a left turn (w > 0) places the front feet to the left, the rear feet to the right
    assert d[0, 1] > 0 and d[1, 1] > 0 and d[2, 1] < 0 and d[3, 1] < 0


@pytest.mark.parametrize(
    "twist",
    [
        Twist(0.1, 0.0, 0.0),
        Twist(0.0, 0.05, 0.0),
        Twist(-0.08, 0.03, -0.7),
        Twist(0.12, -0.04, 1.2),
    ],
)
@pytest.mark.parametrize("gait", ["continuous", "discontinuous"])
def test_the_twist_four_feet_imply_is_the_command(twist, gait):
    params = GAIT.replace(gait=gait, beta=0.8, period_s=0.25)
    strokes = leg_strokes(params, twist)
    got = implied_twist(params, strokes)
    assert np.allclose(got.as_array(), twist.as_array(), atol=1e-9)
    assert twist_residual_mps(params, strokes) < 1e-12


def test_straight_walking_at_the_gaits_own_speed_is_the_gaits_own_stroke():
    strokes = leg_strokes(GAIT, Twist(GAIT.kinematic_speed_mps, 0.0, 0.0))
    assert np.allclose(strokes.xs_mm, GAIT.xs_mm, atol=1e-12)
    assert np.allclose(strokes.xg_mm, GAIT.xg_mm, atol=1e-12)
    t = np.linspace(0.0, 2.0, 101)
    plain, plain_contact = leg_frame_targets(GAIT, t)
    steered, steered_contact = leg_frame_targets(GAIT, t, strokes)
    assert np.allclose(plain, steered, atol=1e-12) and np.array_equal(
        plain_contact, steered_contact
    )


def test_a_support_foot_moves_at_minus_the_ground_velocity_of_its_point():
    twist = Twist(0.05, -0.02, 0.8)
    gait = GAIT.replace(period_s=0.5)
    strokes = leg_strokes(gait, twist)
    # mid-support: the feet on the ground, sampled 1 ms apart
    t = np.array([0.0, 0.001]) + 0.15
    feet, contact = leg_frame_targets(gait, t, strokes)
    on_ground = contact[0] & contact[1]
    assert on_ground.any()
    velocity = (feet[1, :, :2] - feet[0, :, :2]) / 0.001 / 1000.0  # m/s, body frame
    r = CENTRES
    ground = np.stack(
        [twist.vx_mps - twist.wz_radps * r[:, 1], twist.vy_mps + twist.wz_radps * r[:, 0]], -1
    )
    # the stroke is the chord at the centre's velocity: exact there, the same everywhere on it
    assert np.allclose(velocity[on_ground], -ground[on_ground], rtol=1e-9, atol=1e-12)


def test_a_command_beyond_the_leg_limit_is_refused_naming_the_leg():
    with pytest.raises(ParameterError, match="leg limit") as err:
        leg_strokes(GAIT.replace(period_s=4.0), Twist(0.0, 0.0, 1.5))
    assert "leg F" in str(err.value) or "leg R" in str(err.value)


def test_a_nan_command_is_refused():
    with pytest.raises(ParameterError, match="not finite"):
        Twist(math.nan, 0.0, 0.0)


def test_between_nodes_the_stroke_twist_is_interpolated_not_the_gain():
    from dogzilla_gait.policies.command_table import CommandTable, TableRow
    from dogzilla_gait.policies.steer import implied_twist

    axes = ((0.0, 0.1), (0.0,), (0.0, 1.0))
    rows = {}
    for i, vx in enumerate(axes[0]):
        for k, wz in enumerate(axes[2]):
            # a node that commands no turn carries an arbitrary gain_wz (3.0): it must not
            # leak into its neighbours' turns
            gain_wz = 3.0 if wz == 0 else 0.8
            values = (0.0, 0.0, 105.0, 15.0, 0.6, 0.4, 1.2, 1.0, gain_wz)
            rows[(i, 0, k)] = TableRow(Twist(vx, 0.0, wz), values)
    params, strokes = CommandTable(axes, rows).gait_for(Twist(0.05, 0.0, 0.5))
    # written out: vx 0.05 x 1.2 = 0.06 m/s; wz: half of the wz = 1 nodes' 1 x 0.8 = 0.4
    assert implied_twist(params, strokes).as_array() == pytest.approx([0.06, 0.0, 0.4], abs=1e-12)
