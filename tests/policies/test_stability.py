"""Stability margins (thesis §2.2) on hand-drawn polygons and against a SciPy hull oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, QhullError

from dogzilla_gait.policies.gait_theory import (
    longitudinal_stability_margin,
    static_stability_margin,
)

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
ALL = np.ones(4, dtype=bool)


def ssm(com, feet=SQUARE, contacts=ALL):
    return float(static_stability_margin(np.array(com, dtype=float), feet, np.array(contacts)))


def test_unit_square():
    assert ssm([0.5, 0.5]) == pytest.approx(0.5)
    assert ssm([0.25, 0.5]) == pytest.approx(0.25)
    assert ssm([1.0, 0.5]) == pytest.approx(0.0, abs=1e-15)  # on an edge
    assert ssm([2.0, 0.5]) == pytest.approx(-1.0)  # outside: minus the distance
    assert ssm([2.0, 2.0]) == pytest.approx(-math.sqrt(2))  # nearest is a corner
    # feet order and a z column do not matter
    shuffled = np.c_[SQUARE[[2, 0, 3, 1]], np.full(4, -0.1)]
    assert ssm([0.5, 0.25], shuffled) == pytest.approx(0.25)


def test_triangle_and_point_inside_the_hull():
    # Right triangle 3-4-5: its incircle has radius (3 + 4 - 5)/2 = 1, centred at (1, 1).
    tri = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0], [5.0, 5.0]])
    three = np.array([True, True, True, False])
    assert ssm([1.0, 1.0], tri, three) == pytest.approx(1.0)
    assert ssm([0.5, 1.0], tri, three) == pytest.approx(0.5)
    assert ssm([-1.0, 1.0], tri, three) == pytest.approx(-1.0)
    # A fourth contact inside the triangle does not change the polygon.
    inner = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0], [1.0, 0.8]])
    assert ssm([1.0, 1.0], inner, ALL) == pytest.approx(1.0)


def test_two_contacts_is_minus_the_distance_to_the_segment():
    feet = np.array([[0.0, 0.0], [2.0, 0.0], [9.0, 9.0], [9.0, -9.0]])
    two = np.array([True, True, False, False])
    assert ssm([1.0, 1.0], feet, two) == pytest.approx(-1.0)
    assert ssm([3.0, 0.0], feet, two) == pytest.approx(-1.0)  # beyond an end point
    assert ssm([1.0, 0.0], feet, two) == pytest.approx(0.0, abs=1e-15)  # on it
    # collinear contacts are a segment too
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [9.0, 9.0]])
    assert ssm([1.0, 0.5], line, [True, True, True, False]) == pytest.approx(-0.5)


def test_one_and_no_contact():
    one = np.array([True, False, False, False])
    assert ssm([3.0, 4.0], SQUARE, one) == pytest.approx(-5.0)
    assert ssm([0.5, 0.5], SQUARE, np.zeros(4, dtype=bool)) == -math.inf


def test_vectorised_over_samples_with_broadcasting():
    com = np.array([[0.5, 0.5], [2.0, 0.5], [0.5, 0.5]])
    contacts = np.array([ALL, ALL, [True, False, False, False]])
    got = static_stability_margin(com, SQUARE, contacts)
    np.testing.assert_allclose(got, [0.5, -1.0, -math.sqrt(0.5)])
    batch = static_stability_margin(np.array([0.5, 0.5]), np.stack([SQUARE, 2 * SQUARE]))
    np.testing.assert_allclose(batch, [0.5, 0.5])


def _segment_distance(p, a, b):
    e = b - a
    s = min(max(np.dot(p - a, e) / np.dot(e, e), 0.0), 1.0)
    return float(np.linalg.norm(p - (a + s * e)))


def _hull_oracle(com, points):
    """Signed distance to the convex hull of ``points`` via scipy.spatial.ConvexHull."""
    hull = ConvexHull(points)
    # equations: n·x + d <= 0 inside, with unit normals n
    offsets = hull.equations[:, :2] @ com + hull.equations[:, 2]
    if np.all(offsets <= 0):
        return float(-offsets.max())
    ring = points[hull.vertices]
    return -min(
        _segment_distance(com, ring[i], ring[(i + 1) % len(ring)]) for i in range(len(ring))
    )


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 6))
def test_static_margin_equals_the_convex_hull_oracle(seed, n):
    rng = np.random.default_rng(seed)
    feet = rng.uniform(-1, 1, size=(n, 2))
    contacts = np.ones(n, dtype=bool)
    n_contacts = int(rng.integers(3, n + 1))
    contacts[rng.permutation(n)[n_contacts:]] = False
    on = feet[contacts]
    area = ConvexHull(on).volume
    if area < 1e-3:  # nearly collinear: the oracle's qhull gets fragile
        return
    coms = rng.uniform(-1.5, 1.5, size=(8, 2))
    got = static_stability_margin(coms, feet, contacts)
    expected = [_hull_oracle(c, on) for c in coms]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


RECT = np.array([[-1.0, -1.0], [3.0, -1.0], [3.0, 1.0], [-1.0, 1.0]])
TRAPEZOID = np.array([[0.0, 0.0], [4.0, 0.0], [3.0, 2.0], [1.0, 2.0]])


def test_longitudinal_margin_on_a_rectangle():
    lsm = longitudinal_stability_margin
    # COM at the origin: 3 to the front edge, 1 to the rear edge
    assert float(lsm(np.zeros(2), RECT)) == pytest.approx(1.0)
    assert float(lsm(np.array([0.5, 0.0]), RECT)) == pytest.approx(1.5)
    assert float(lsm(np.array([2.5, 0.9]), RECT)) == pytest.approx(0.5)  # near a long side
    assert float(lsm(np.zeros(2), RECT, direction=(-1.0, 0.0))) == pytest.approx(1.0)
    assert float(lsm(np.zeros(2), RECT, direction=(0.0, 2.0))) == pytest.approx(1.0)
    assert float(lsm(np.array([4.0, 0.0]), RECT)) == pytest.approx(-1.0)  # outside: S_SM


def test_longitudinal_margin_on_a_trapezoid():
    # At y = 1 the slanted sides are at x = 0.5 (left) and x = 3.5 (right).
    lsm = float(longitudinal_stability_margin(np.array([1.0, 1.0]), TRAPEZOID))
    assert lsm == pytest.approx(0.5)
    # The static margin is smaller: distance to the left side 2x - y = 0 is 1/√5.
    ssm_value = float(static_stability_margin(np.array([1.0, 1.0]), TRAPEZOID))
    assert ssm_value == pytest.approx(1 / math.sqrt(5))
    assert float(longitudinal_stability_margin(np.array([2.0, 1.0]), TRAPEZOID)) == pytest.approx(
        1.5
    )
    # Crab direction at 45°: from (2, 0.5) the ray hits the right side 2x + y = 8 at
    # t = 3.5/(1.5 √2) and the rear along -u hits the bottom y = 0 at t = 0.5 √2.
    u = (1.0, 1.0)
    crab = float(longitudinal_stability_margin(np.array([2.0, 0.5]), TRAPEZOID, direction=u))
    assert crab == pytest.approx(min(3.5 / (1.5 * math.sqrt(2)), 0.5 * math.sqrt(2)))


def test_longitudinal_margin_with_three_contacts_and_vectorised():
    feet = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    # front-left lifted in the second sample: the triangle FR, RL, RR
    contacts = np.array([[True] * 4, [False, True, True, True]])
    got = longitudinal_stability_margin(np.array([[0.0, 0.0], [-0.5, 0.0]]), feet, contacts)
    # second: COM at (-0.5, 0): rear edge x = -1 (0.5), front along the hypotenuse x = -y -> 0.5
    np.testing.assert_allclose(got, [1.0, 0.5])


def _support_oracle(com, points):
    """Signed margin to the support set of ``points`` (hull, segment or point); -inf if none."""
    if len(points) == 0:
        return -math.inf
    if len(np.unique(points, axis=0)) >= 3:
        try:
            return _hull_oracle(com, points)
        except QhullError:  # all on one line
            pass
    order = np.lexsort(points.T[::-1])  # the two ends of the (possibly one-point) segment
    a, b = points[order[0]], points[order[-1]]
    if np.array_equal(a, b):
        return -float(np.linalg.norm(com - a))
    return -_segment_distance(com, a, b)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6))
def test_every_contact_pattern_of_a_batch_matches_the_oracle(seed, n):
    # One batch holds every kind of sample at once, as a rollout does: each sample has its
    # own contact pattern (none to all), some with feet on one line or on the same spot.
    rng = np.random.default_rng(seed)
    m = 64
    feet = rng.uniform(-1, 1, size=(m, n, 2))
    kind = rng.integers(0, 3, size=m)
    if n >= 2:
        feet[kind == 1, -1] = feet[kind == 1, 0]  # two feet on the same spot
    feet[kind == 2, :, 1] = 0.25  # every foot on one line
    contacts = rng.random((m, n)) < rng.uniform(0.2, 1.0)
    coms = rng.uniform(-1.5, 1.5, size=(m, 2))
    got = static_stability_margin(coms, feet, contacts)
    assert got.shape == (m,)
    for k in range(m):
        on = feet[k][contacts[k]]
        distinct = np.unique(on, axis=0)
        if kind[k] == 0 and len(distinct) >= 3 and ConvexHull(distinct).volume < 1e-3:
            continue  # nearly collinear by chance: the oracle's qhull gets fragile
        expected = _support_oracle(coms[k], on)
        if math.isinf(expected):
            assert got[k] == expected
        else:
            assert got[k] == pytest.approx(expected, abs=1e-9), (k, kind[k], contacts[k])
