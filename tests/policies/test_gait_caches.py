"""The command gait's plain-float and cached paths against independent computations.

The step height cap against a bilinear interpolation written here (two ``np.interp``
passes), the stroke limit against the cap it is defined by, the cached step profile of a
half cycle against the uncached generator at the same times, and the cached matrix of the
implied twist against equations built here from the leg frames' origins.
"""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait.policies import command_gait as cg
from dogzilla_gait.policies.gait import GaitParams, LegStrokes, leg_frame_targets
from dogzilla_gait.policies.kinematics import leg_frame_to_body
from dogzilla_gait.policies.steer import Twist, implied_twist, stroke_time_s


def _bilinear(dx: float, dy: float) -> float:
    """The cap table interpolated along y in every row, then along x (clamped at the ends)."""
    x = min(abs(dx), cg.CAP_DX_MM[-1])
    y = min(abs(dy), cg.CAP_DY_MM[-1])
    column = np.array([np.interp(y, cg.CAP_DY_MM, row) for row in cg.ZM_CAP_MM])
    return float(np.interp(x, cg.CAP_DX_MM, column))


def test_the_step_height_cap_is_the_tables_bilinear_interpolation():
    rng = np.random.default_rng(0)
    strokes = rng.uniform(-80.0, 80.0, (500, 2))
    got = cg.zm_cap_mm(strokes)
    assert got.shape == (500,)
    want = [_bilinear(dx, dy) for dx, dy in strokes]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # at the nodes: the table itself, either sign
    i, j = 5, 3
    node = np.array([-cg.CAP_DX_MM[i], cg.CAP_DY_MM[j]])
    assert float(cg.zm_cap_mm(node)) == cg.ZM_CAP_MM[i, j]


def test_the_stroke_limit_is_where_the_cap_reaches_the_lowest_step_height():
    for dy in np.linspace(-cg.DY_MAX_MM, cg.DY_MAX_MM, 41):
        limit = float(cg.stroke_x_limit_mm(np.array(dy)))
        assert 0.0 < limit < cg.CAP_DX_MM[-1]
        assert _bilinear(limit, dy) == pytest.approx(cg.ZM_MIN_MM, abs=1e-9)
        assert _bilinear(limit - 0.5, dy) > cg.ZM_MIN_MM
        assert _bilinear(limit + 0.5, dy) < cg.ZM_MIN_MM
    assert cg.stroke_x_limit_mm(np.zeros((2, 3))).shape == (2, 3)


def test_a_safe_gait_keeps_every_stroke_inside_its_limits():
    rng = np.random.default_rng(1)
    for _ in range(200):
        strokes = rng.uniform(-90.0, 90.0, (4, 2))
        gait = cg.safe_gait(strokes, rng.uniform(0.0, 20.0))
        dy = np.clip(strokes[:, 1], -cg.DY_MAX_MM, cg.DY_MAX_MM)
        limit = np.array([float(cg.stroke_x_limit_mm(np.array(v))) for v in dy])
        np.testing.assert_array_equal(gait.strokes_mm[:, 1], dy)
        np.testing.assert_array_equal(gait.strokes_mm[:, 0], np.clip(strokes[:, 0], -limit, limit))
        cap = min(_bilinear(dx, dy) for dx, dy in gait.strokes_mm)
        assert cg.ZM_MIN_MM <= gait.zm_mm <= max(cap, cg.ZM_MIN_MM) + 1e-9


def test_the_cached_half_cycle_profile_gives_the_generators_feet():
    rng = np.random.default_rng(2)
    for half in list(range(12)) + [3, 0, 7]:  # repeats come from the cache
        command = Twist(*rng.uniform([-0.15, -0.1, -1.5], [0.3, 0.1, 1.5]))
        gait = cg.half_cycle_gait(command, rng.uniform(-1, 1, cg.ACTION_SIZE))
        ticks = cg.half_cycle_ticks(half)
        feet, support = cg.half_cycle_feet(gait, ticks)
        want_feet, want_support = leg_frame_targets(
            gait.params, ticks.astype(float) * cg.SAMPLE_PERIOD_S, gait.leg_strokes
        )
        np.testing.assert_array_equal(feet, want_feet)
        np.testing.assert_array_equal(support, want_support)
    with pytest.raises(ValueError):
        support[0, 0] = not support[0, 0]  # shared by every caller: read-only


def test_the_base_gait_is_the_fixed_trot_at_the_step_height():
    gait = cg.base_gait(12.5)
    assert gait == GaitParams(
        xs_mm=0.0, xg_mm=0.0, zn_mm=cg.ZN_MM, zm_mm=12.5, beta=cg.BETA, period_s=cg.PERIOD_S,
        shape=cg.SHAPE, phase_order=cg.PHASE_ORDER,
    )  # fmt: skip
    assert cg.base_gait(np.float64(12.5)) is gait  # frozen, so made once per step height
    assert type(cg.base_gait(np.float32(7.0)).zm_mm) is float


def _twist_by_hand(params: GaitParams, strokes: LegStrokes) -> np.ndarray:
    """v + w x r_i = stroke_i / S for every leg, solved by least squares, built here."""
    rows, rhs = [], []
    s_ms = stroke_time_s(params) * 1000.0
    for leg in range(4):
        centre = [
            (strokes.xs_mm[leg] + strokes.xg_mm[leg]) / 2.0,
            (strokes.ys_mm[leg] + strokes.yg_mm[leg]) / 2.0,
            params.zn_mm,
        ]
        rx, ry, _ = _body(leg, centre)
        rows += [[1.0, 0.0, -ry], [0.0, 1.0, rx]]
        rhs += [
            (strokes.xg_mm[leg] - strokes.xs_mm[leg]) / s_ms,
            (strokes.yg_mm[leg] - strokes.ys_mm[leg]) / s_ms,
        ]
    return np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]


def _body(leg: int, centre_mm) -> np.ndarray:
    """One leg's leg-frame point in the body frame, m (all four legs converted, one kept)."""
    points = np.zeros((4, 3))
    points[leg] = centre_mm
    return leg_frame_to_body(points)[leg]


@pytest.mark.parametrize("centre_x_mm, centre_y_mm", [(0.0, 0.0), (6.0, -3.0), (-4.0, 2.0)])
def test_the_implied_twist_solves_the_equations_of_its_strokes(centre_x_mm, centre_y_mm):
    params = cg.base_gait(10.0)
    rng = np.random.default_rng(3)
    for _ in range(5):
        half = rng.uniform(-20.0, 20.0, (4, 2))
        strokes = LegStrokes(
            centre_x_mm - half[:, 0],
            centre_x_mm + half[:, 0],
            centre_y_mm - half[:, 1],
            centre_y_mm + half[:, 1],
        )
        got = implied_twist(params, strokes).as_array()
        np.testing.assert_allclose(got, _twist_by_hand(params, strokes), rtol=0, atol=1e-12)
