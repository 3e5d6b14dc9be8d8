"""Leg kinematics against thesis eq. 11, symmetry, hand-computed poses and a numerical oracle.

Every expected number here comes from the thesis' equations typed below or from
trigonometry done by hand, never from the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from dogzilla_gait.errors import DogzillaError, UnreachableError
from dogzilla_gait.evaluation import ik_numeric
from dogzilla_gait.policies.kinematics import (
    JOINT_LIMITS_RAD,
    LEG_LIMIT_MM,
    LEG_NAMES,
    LEGS,
    body_to_leg_frame,
    foot_position,
    foot_positions,
    get_leg,
    joint_angles,
    joint_angles_all,
    leg_frame_to_body,
    servo_to_joint,
    within_joint_limits,
)

# Thesis table 9, metres.
L, W, L1, L2, L3 = 0.150, 0.045, 0.0316, 0.060, 0.075

# Hips (shoulder axes) in the body frame, from table 9: FL, FR, RL, RR.
HIPS = {
    "FL": np.array([L / 2, W / 2, 0.0]),
    "FR": np.array([L / 2, -W / 2, 0.0]),
    "RL": np.array([-L / 2, W / 2, 0.0]),
    "RR": np.array([-L / 2, -W / 2, 0.0]),
}
SIDE = {"FL": 1.0, "FR": -1.0, "RL": 1.0, "RR": -1.0}


def thesis_eq11(t1: float, t2: float, t3: float):
    """Thesis eq. 11, front-left leg, the thesis' frame (z along the hanging leg, down)."""
    S1, C1 = math.sin(t1), math.cos(t1)
    S2, C2 = math.sin(t2), math.cos(t2)
    S3, C3 = math.sin(t3), math.cos(t3)
    S23 = math.sin(t2 + t3)
    Px = L / 2 + L3 * S23 + L2 * S2
    Py = W / 2 + L3 * (S1 * S2 * S3 - C2 * C3 * S1) + L1 * C1 - L2 * C2 * S1
    Pz = L1 * S1 - L3 * (C1 * S2 * S3 - C1 * C2 * C3) + L2 * C1 * C2
    return Px, Py, Pz


def thesis_foot(q, leg: str) -> np.ndarray:
    """Eq. 11 in the project's body frame for any leg, by the documented symmetry.

    Front-left: (x, y, z) = (Px, Py, -Pz). Right legs: the mirror image across the x-z plane
    (y -> -y) with the same angles. Rear legs: the front leg translated back by L.
    """
    Px, Py, Pz = thesis_eq11(*q)
    x, y, z = Px, Py, -Pz
    if SIDE[leg] < 0:
        y = -y
    if leg.startswith("R"):
        x -= L
    return np.array([x, y, z])


angle = st.floats(-math.pi, math.pi, allow_nan=False)
legs = st.sampled_from(LEG_NAMES)


def _in_limits(joint: int):
    lo, hi = JOINT_LIMITS_RAD[joint]
    return st.floats(float(lo), float(hi), allow_nan=False)


limited_q = st.tuples(_in_limits(0), _in_limits(1), _in_limits(2))


def _reach_down(q) -> float:
    """Foot depth below the shoulder axis in the leg's plane, L2 cos θ2 + L3 cos(θ2 + θ3)."""
    return L2 * math.cos(q[1]) + L3 * math.cos(q[1] + q[2])


# ---------------------------------------------------------------------------------------
# Forward kinematics
# ---------------------------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(t1=angle, t2=angle, t3=angle)
def test_front_left_fk_is_thesis_eq11(t1, t2, t3):
    Px, Py, Pz = thesis_eq11(t1, t2, t3)
    got = foot_position(np.array([t1, t2, t3]), "FL")
    np.testing.assert_allclose(got, [Px, Py, -Pz], rtol=0, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(t1=angle, t2=angle, t3=angle, leg=legs)
def test_every_leg_fk_is_eq11_mirrored_and_translated(t1, t2, t3, leg):
    q = np.array([t1, t2, t3])
    np.testing.assert_allclose(foot_position(q, leg), thesis_foot(q, leg), rtol=0, atol=1e-12)


def test_fk_accepts_a_leg_object_name_or_index_and_all_legs_at_once():
    rng = np.random.default_rng(3)
    q = rng.uniform(-math.pi, math.pi, size=(50, 4, 3))
    feet = foot_positions(q)
    assert feet.shape == (50, 4, 3)
    for i, name in enumerate(LEG_NAMES):
        expected = np.array([thesis_foot(qq, name) for qq in q[:, i]])
        np.testing.assert_allclose(feet[:, i], expected, atol=1e-12)
        for handle in (name, name.lower(), i, LEGS[i]):
            np.testing.assert_allclose(foot_position(q[:, i], handle), expected, atol=1e-12)


@pytest.mark.parametrize("leg", LEG_NAMES)
def test_hand_computed_poses(leg):
    hip, s = HIPS[leg], SIDE[leg]
    cases = [
        # all zero: the leg hangs straight, thigh joint L1 outboard
        ((0.0, 0.0, 0.0), (0.0, s * L1, -(L2 + L3))),
        # thigh 90°: the straight leg points forward
        ((0.0, math.pi / 2, 0.0), (L2 + L3, s * L1, 0.0)),
        # thigh 0, calf 90°: thigh down, calf forward
        ((0.0, 0.0, math.pi / 2), (L3, s * L1, -L2)),
        # thigh 30°, calf 60°: calf horizontal, L2 sin 30° + L3 forward, L2 cos 30° down
        ((0.0, math.pi / 6, math.pi / 3), (L2 / 2 + L3, s * L1, -L2 * math.sqrt(3) / 2)),
        # shoulder 90°: the straight leg points inwards, thigh joint L1 below the axis
        ((math.pi / 2, 0.0, 0.0), (0.0, -s * (L2 + L3), -L1)),
        # shoulder -90°: the leg points outwards, thigh joint L1 above the axis
        ((-math.pi / 2, 0.0, 0.0), (0.0, s * (L2 + L3), L1)),
    ]
    for q, offset in cases:
        np.testing.assert_allclose(
            foot_position(np.array(q), leg), hip + np.array(offset), atol=1e-12, err_msg=str(q)
        )


@pytest.mark.parametrize("leg", LEG_NAMES)
def test_leg_frame_origin_is_the_thigh_joint_and_z_points_down(leg):
    # Straight hanging leg: 135 mm straight below the thigh joint in the vendor leg frame.
    p = body_to_leg_frame(foot_position(np.zeros(3), leg), leg)
    np.testing.assert_allclose(p, [0.0, 0.0, (L2 + L3) * 1000], atol=1e-9)
    box = np.array([[35.0, -18.0, 75.0], [-35.0, 18.0, 115.0]])
    np.testing.assert_allclose(body_to_leg_frame(leg_frame_to_body(box, leg), leg), box, atol=1e-9)
    body = leg_frame_to_body(np.array([10.0, 5.0, 100.0]), leg)
    np.testing.assert_allclose(
        body, HIPS[leg] + [0.010, SIDE[leg] * L1 + 0.005, -0.100], atol=1e-12
    )


def test_vendor_reset_pose_is_the_default_stance():
    """Documented calibration check: reset pose (calf 14°, thigh 48°) stands ≈ 105 mm high."""
    q = servo_to_joint(np.array([0.0, 48.0, 14.0]))  # (shoulder, thigh, calf) servo degrees
    # Thigh -48°, calf 76°: thigh back, then calf forward (thigh + calf = 28° forward).
    np.testing.assert_allclose(np.rad2deg(q), [0.0, -48.0, 76.0], atol=1e-12)
    x = L2 * math.sin(math.radians(-48)) + L3 * math.sin(math.radians(28))
    down = L2 * math.cos(math.radians(48)) + L3 * math.cos(math.radians(28))
    p = body_to_leg_frame(foot_position(q, "FL"), "FL")
    np.testing.assert_allclose(p, [x * 1000, 0.0, down * 1000], atol=1e-9)
    assert abs(p[2] - 105) < 2 and abs(p[0] + 9) < 1


def test_get_leg_rejects_unknown_legs():
    assert get_leg("rr") is LEGS[3]
    for bad in ("XX", 4, -1, 1.5):
        with pytest.raises(ValueError):
            get_leg(bad)


# ---------------------------------------------------------------------------------------
# Inverse kinematics
# ---------------------------------------------------------------------------------------
@settings(max_examples=400, deadline=None)
@given(q=limited_q.filter(lambda q: _reach_down(q) > 1e-3), leg=legs)
def test_ik_inverts_fk_inside_the_joint_limits(q, leg):
    q = np.array(q)
    p = thesis_foot(q, leg)
    got = joint_angles(p, leg)
    np.testing.assert_allclose(got, q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(foot_position(got, leg), p, rtol=0, atol=1e-9)


coord = {
    axis: st.floats(float(LEG_LIMIT_MM[i, 0]), float(LEG_LIMIT_MM[i, 1]), allow_nan=False)
    for i, axis in enumerate("xyz")
}


@settings(max_examples=400, deadline=None)
@given(x=coord["x"], y=coord["y"], z=coord["z"], leg=legs, knee=st.sampled_from(["back", "front"]))
def test_fk_inverts_ik_on_the_leg_limit_box(x, y, z, leg, knee):
    p = leg_frame_to_body(np.array([x, y, z]), leg)
    q = joint_angles(p, leg, knee=knee)
    np.testing.assert_allclose(thesis_foot(q, leg), p, rtol=0, atol=1e-9)
    assert (q[2] > 0) == (knee == "back")  # knee back: calf angle > 0
    if knee == "back":
        assert within_joint_limits(q)


def test_ik_round_trip_vectorised_over_many_poses_and_all_legs():
    rng = np.random.default_rng(7)
    q = rng.uniform(JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1], size=(20000, 4, 3))
    keep = (L2 * np.cos(q[..., 1]) + L3 * np.cos(q[..., 1] + q[..., 2])).min(axis=1) > 1e-3
    q = q[keep]
    assert len(q) > 5000
    p = np.stack([[thesis_foot(qq, name) for name, qq in zip(LEG_NAMES, row)] for row in q[:500]])
    np.testing.assert_allclose(joint_angles_all(p), q[:500], atol=1e-9)
    feet = foot_positions(q)
    back = joint_angles_all(feet)
    np.testing.assert_allclose(back, q, atol=1e-9)
    np.testing.assert_allclose(foot_positions(back), feet, atol=1e-9)
    for i, name in enumerate(LEG_NAMES):
        np.testing.assert_allclose(joint_angles(feet[:, i], name), q[:, i], atol=1e-9)


@pytest.mark.parametrize("leg", LEG_NAMES)
def test_unreachable_targets_raise_or_are_masked(leg):
    hip = HIPS[leg]
    thigh_joint = hip + [0.0, SIDE[leg] * L1, 0.0]
    reachable = hip + [0.0, SIDE[leg] * L1, -0.1]
    too_far = hip + [0.0, SIDE[leg] * L1, -(L2 + L3) - 1e-4]
    far_forward = hip + [0.2, 0.0, -0.05]
    on_the_axis = hip + [0.0, 0.0, -0.02]  # closer to the shoulder axis than L1
    too_close = thigh_joint + [0.0, 0.0, -0.01]  # nearer the thigh joint than L3 - L2
    bad = [too_far, far_forward, on_the_axis, too_close]
    for target in bad:
        with pytest.raises(UnreachableError) as info:
            joint_angles(np.array(target), leg)
        assert isinstance(info.value, DogzillaError) and info.value.fix
    targets = np.array([reachable] + bad)
    q, mask = joint_angles(targets, leg, return_mask=True)
    assert q.shape == (5, 3) and np.all(np.isfinite(q))
    assert mask.tolist() == [True, False, False, False, False]
    np.testing.assert_allclose(foot_position(q[0], leg), reachable, atol=1e-12)
    with pytest.raises(UnreachableError, match="index"):
        joint_angles(targets, leg)


def test_unreachable_in_all_legs_masks_per_leg():
    stance = leg_frame_to_body(np.tile([0.0, 0.0, 105.0], (3, 4, 1)))
    stance[1, 2] += [0.0, 0.0, -0.2]  # rear-left of the second sample far below
    q, mask = joint_angles_all(stance, return_mask=True)
    expected = np.ones((3, 4), dtype=bool)
    expected[1, 2] = False
    assert np.array_equal(mask, expected)
    with pytest.raises(UnreachableError, match=r"\(1, 2\)"):
        joint_angles_all(stance)


def test_knee_must_be_back_or_front():
    with pytest.raises(ValueError, match="knee"):
        joint_angles(np.array([0.075, 0.054, -0.1]), "FL", knee="sideways")


# ---------------------------------------------------------------------------------------
# The thesis' own method: least squares on eq. 11/12 (test oracle)
# ---------------------------------------------------------------------------------------
def _oracle(target: np.ndarray, leg: str) -> np.ndarray:
    """Eq. 12: eq. 11 equal to the target, solved by least squares from mid-range angles."""
    start = JOINT_LIMITS_RAD.mean(axis=1)
    sol = least_squares(
        lambda q: thesis_foot(q, leg) - target, start, xtol=1e-14, ftol=1e-14, gtol=1e-14
    )
    assert np.linalg.norm(thesis_foot(sol.x, leg) - target) < 1e-10
    return sol.x


@settings(max_examples=60, deadline=None)
@given(x=coord["x"], y=coord["y"], z=coord["z"], leg=legs)
def test_closed_form_ik_equals_least_squares_on_eq12(x, y, z, leg):
    target = leg_frame_to_body(np.array([x, y, z]), leg)
    np.testing.assert_allclose(joint_angles(target, leg), _oracle(target, leg), atol=1e-7)


def test_ik_numeric_module_is_eq11_and_agrees_with_the_closed_form():
    rng = np.random.default_rng(11)
    q = rng.uniform(-math.pi, math.pi, size=(40, 3))
    for name in LEG_NAMES:
        ours = np.array([thesis_foot(qq, name) for qq in q])
        np.testing.assert_allclose(ik_numeric.thesis_foot_position(q, name), ours, atol=1e-12)
        eq11 = np.array([thesis_eq11(*qq) for qq in q])
        np.testing.assert_allclose(ik_numeric.thesis_eq11(q), eq11, atol=1e-12)
    box = rng.uniform(LEG_LIMIT_MM[:, 0], LEG_LIMIT_MM[:, 1], size=(8, 3))
    for name in LEG_NAMES:
        targets = leg_frame_to_body(box, name)
        q_ls, residual = ik_numeric.solve_many(targets, name)
        assert q_ls.shape == (8, 3) and residual.shape == (8,)
        assert np.all(residual < 1e-10)
        np.testing.assert_allclose(q_ls, joint_angles(targets, name), atol=1e-7)
