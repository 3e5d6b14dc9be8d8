"""The step-function gait against thesis eqs. 18-31 and listing 13, typed out here.

Times of the events come from the thesis: leg i touches down at Φi·T (eqs. 24-27), stays
on the ground for β·T and then transfers for Tm = (1 - β)·T; the discontinuous gait moves
its legs one at a time in the order 4-2-3-1 with two body-propulsion phases (eq. 17).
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
    foot_trajectory,
    joint_trajectory,
    leg_frame_targets,
    sample_times,
)
from dogzilla_gait.policies.gait_theory import support_indicators
from dogzilla_gait.policies.kinematics import (
    LEGS,
    foot_positions,
    leg_frame_to_body,
    within_joint_limits,
    within_leg_limit,
)
from tests.policies.strategies import gait_params

FL, FR, RL, RR = range(4)  # LEGS order = thesis legs 1, 2, 3, 4


def F(x: float) -> float:
    """Thesis eq. 28: frac(x) for x >= 0, 1 - frac(|x|) below."""
    return x - math.floor(x) if x >= 0 else 1 - (abs(x) - math.floor(abs(x)))


def thesis_phases(beta: float):
    """Thesis eqs. 24-27: Φ1 = 0, Φ2 = 1/2, Φ3 = β, Φ4 = F(β - 1/2)."""
    return [0.0, 0.5, beta, F(beta - 0.5)]


def lift_time(p: GaitParams, leg: int) -> float:
    """When leg's transfer starts, s. Continuous: at touch-down + β·T. Discontinuous: the
    sequence 4-2-3-1 (RR, FR, propulsion, RL, FL, propulsion) of eq. 17."""
    a = 1 - p.beta
    if p.gait == "continuous":
        return ((thesis_phases(p.beta)[leg] + p.beta) % 1.0) * p.period_s
    b = (1 - 4 * a) / 2  # each body-propulsion phase, fraction of T
    return {RR: 0.0, FR: a, RL: 2 * a + b, FL: 3 * a + b}[leg] * p.period_s


def eq29(t: float, s: float, g: float, tm: float) -> float:
    """Thesis eq. 29 (and 30 with y): start, ramp, goal over one transfer of Tm."""
    if t < tm / 4:
        return s
    if t < tm / 2:
        return s + 4 * (g - s) / tm * (t - tm / 4)
    return g


def eq31(t: float, zn: float, zm: float, tm: float) -> float:
    """Thesis eq. 31 (its z points down and its Zm < 0 lifts the foot)."""
    if t < tm / 4:
        return zn + 4 * zm / tm * t
    if t < tm / 2:
        return zn + zm
    return zn + 2 * zm - 2 * zm / tm * t


def at(p: GaitParams, t: float):
    feet, contacts = leg_frame_targets(p, np.array(t))
    return feet, contacts


CONT = GaitParams(
    xs_mm=-20, xg_mm=25, ys_mm=-5, yg_mm=8, zn_mm=100, zm_mm=12, beta=0.75, period_s=2.0
)
DISC = CONT.replace(gait="discontinuous", beta=0.85, period_s=3.0)
ELLIPSE = CONT.replace(shape="ellipse", beta=0.8)


# ---------------------------------------------------------------------------------------
# Transfer: eqs. 29-31
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("p", [CONT, DISC, CONT.replace(beta=0.6, period_s=1.3)])
@pytest.mark.parametrize("leg", range(4))
def test_transfer_values_are_eqs29_to_31(p, leg):
    tm = (1 - p.beta) * p.period_s
    taus = list(np.linspace(0, tm, 37)[1:-1]) + [tm / 8, 3 * tm / 8, 0.3 * tm, 0.9 * tm]
    for tau in taus:
        feet, contacts = at(p, lift_time(p, leg) + tau)
        expected = [
            eq29(tau, p.xs_mm, p.xg_mm, tm),
            eq29(tau, p.ys_mm, p.yg_mm, tm),
            eq31(tau, p.zn_mm, -p.zm_mm, tm),  # the thesis' Zm is minus our lift
        ]
        np.testing.assert_allclose(feet[leg], expected, atol=1e-6, err_msg=f"tau={tau}")
        assert not contacts[leg]


def test_key_transfer_points_by_hand():
    # CONT: Tm = 0.5 s, front-left lifts at (0 + 0.75)·2 = 1.5 s.
    t0 = 1.5
    cases = {
        0.0625: (-20.0, -5.0, 94.0),  # lifting: half way up at Tm/8
        0.125: (-20.0, -5.0, 88.0),  # top of the lift, not yet moved
        0.1875: (2.5, 1.5, 88.0),  # half way through the forward ramp, carried
        0.25: (25.0, 8.0, 88.0),  # at the goal, starts placing
        0.375: (25.0, 8.0, 94.0),  # placing, half way down
        0.5: (25.0, 8.0, 100.0),  # touch-down
    }
    for tau, expected in cases.items():
        np.testing.assert_allclose(at(CONT, t0 + tau)[0][FL], expected, atol=1e-6)


@pytest.mark.parametrize("p", [CONT, DISC, ELLIPSE])
@pytest.mark.parametrize("leg", range(4))
def test_continuous_at_every_phase_boundary(p, leg):
    tm = (1 - p.beta) * p.period_s
    eps = 1e-10
    for tau in (0.0, tm / 4, tm / 2, tm):
        t = lift_time(p, leg) + tau
        before, after = at(p, t - eps)[0][leg], at(p, t + eps)[0][leg]
        np.testing.assert_allclose(before, after, atol=1e-5, err_msg=f"tau={tau}")


# ---------------------------------------------------------------------------------------
# Support
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("p", [CONT, ELLIPSE, CONT.replace(beta=0.5, xs_mm=30, xg_mm=-30)])
@pytest.mark.parametrize("leg", range(4))
def test_continuous_support_returns_linearly_on_the_ground(p, leg):
    tm = (1 - p.beta) * p.period_s
    support = p.beta * p.period_s
    touchdown = lift_time(p, leg) + tm
    for frac in np.linspace(0, 1, 21)[1:-1]:
        feet, contacts = at(p, touchdown + frac * support)
        expected = [
            p.xg_mm + (p.xs_mm - p.xg_mm) * frac,
            p.yg_mm + (p.ys_mm - p.yg_mm) * frac,
            p.zn_mm,
        ]
        np.testing.assert_allclose(feet[leg], expected, atol=1e-9)
        assert contacts[leg]


@pytest.mark.parametrize("p", [CONT, ELLIPSE, CONT.replace(beta=0.9, period_s=5.0)])
def test_supporting_feet_stand_still_in_the_world_eq13(p):
    """Body moves λ = Rx/β per cycle (eq. 13); a foot on the ground must not slip."""
    t = np.linspace(0, p.period_s, 2001)
    feet, contacts = leg_frame_targets(p, t)
    body_x = (p.xg_mm - p.xs_mm) / p.beta * t / p.period_s
    world_x = feet[..., 0] + body_x[:, None]
    for leg in range(4):
        on = contacts[:, leg]
        runs = np.split(np.flatnonzero(on), np.flatnonzero(np.diff(np.flatnonzero(on)) > 1) + 1)
        for run in runs:
            assert np.ptp(world_x[run, leg]) < 1e-6


@pytest.mark.parametrize(
    "beta, n", [(0.75, 8), (0.875, 16), (0.625, 8), (0.5, 4), (0.75, 40), (0.9, 20)]
)
def test_contacts_equal_the_support_indicators_of_listing13(beta, n):
    p = CONT.replace(beta=beta, period_s=2.0)
    _, contacts = leg_frame_targets(p, sample_times(p, 2.0 / n))
    assert contacts.shape == (n, 4)
    assert np.array_equal(contacts, support_indicators(beta, n))


def test_contacts_beta_075_n8_by_hand_and_event_sequence_4231():
    p = CONT.replace(beta=0.75, period_s=4.0)
    _, contacts = leg_frame_targets(p, np.arange(8) * 0.5)
    expected = np.array(
        [[1, 1, 1, 1, 1, 1, 0, 0], [1, 1, 0, 0, 1, 1, 1, 1], [1, 1, 1, 1, 0, 0, 1, 1],
         [0, 0, 1, 1, 1, 1, 1, 1]], dtype=bool,
    ).T  # fmt: skip
    assert np.array_equal(contacts, expected)
    assert _lift_sequence(p) == [4, 2, 3, 1]


def _lift_sequence(p: GaitParams):
    t = np.linspace(0, p.period_s, 4001)[:-1]
    _, contacts = leg_frame_targets(p, t)
    lifts = []
    for leg in range(4):
        col = contacts[:, leg]
        k = next(k for k in range(len(t)) if col[k - 1] and not col[k])
        lifts.append((k, leg + 1))
    return [leg for _, leg in sorted(lifts)]


def test_ellipse_has_the_same_end_points_and_lift():
    tm = (1 - ELLIPSE.beta) * ELLIPSE.period_s
    t0 = lift_time(ELLIPSE, RL)
    start, end = at(ELLIPSE, t0 + 1e-12)[0][RL], at(ELLIPSE, t0 + tm - 1e-12)[0][RL]
    np.testing.assert_allclose(start, [-20, -5, 100], atol=1e-6)
    np.testing.assert_allclose(end, [25, 8, 100], atol=1e-6)
    middle = at(ELLIPSE, t0 + tm / 2)[0][RL]
    np.testing.assert_allclose(middle, [2.5, 1.5, 88.0], atol=1e-9)  # half way, full lift
    taus = np.linspace(0, tm, 101)[1:-1]
    feet, contacts = leg_frame_targets(ELLIPSE, t0 + taus)
    assert not contacts[:, RL].any()
    assert np.all(np.diff(feet[:, RL, 0]) > 0)  # forward all the way
    assert np.all(feet[:, RL, 2] < 100) and np.all(feet[:, RL, 2] >= 88 - 1e-9)


# ---------------------------------------------------------------------------------------
# The discontinuous (two-phase wave) gait
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("p", [DISC, DISC.replace(beta=0.76), DISC.replace(beta=0.95, xs_mm=30)])
def test_discontinuous_gait_moves_the_body_only_on_four_feet(p):
    n = 6000
    t = np.arange(n) * p.period_s / n
    feet, contacts = leg_frame_targets(p, t)
    in_air = (~contacts).sum(axis=1)
    assert in_air.max() == 1  # one foot in the air at a time
    np.testing.assert_allclose(contacts.mean(axis=0), p.beta, atol=2 / n)
    assert _lift_sequence(p) == [4, 2, 3, 1]
    # Velocity of each foot between samples; the body velocity is minus that of a
    # supporting foot, so all supporting feet share it (no slipping) ...
    dx = np.diff(np.concatenate([feet[..., 0], feet[:1, :, 0]]), axis=0)
    both = contacts & np.roll(contacts, -1, axis=0)  # on the ground at both ends
    for k in range(n):
        moving = dx[k][both[k]]
        assert np.ptp(moving) < 1e-9
        if in_air[k] and in_air[(k + 1) % n]:
            np.testing.assert_allclose(moving, 0.0, atol=1e-9)  # ... zero while one lifts
    # ... and over a cycle the body travels one stroke: stride = stroke.
    body = -np.array([dx[k][both[k]][0] for k in range(n)])
    stroke = p.xg_mm - p.xs_mm
    assert body.sum() == pytest.approx(stroke, abs=1e-6)
    assert p.stride_m == pytest.approx(abs(stroke) / 1000)
    assert p.kinematic_speed_mps == pytest.approx(stroke / 1000 / p.period_s)
    # The two propulsion phases take 1 - 4(1 - β) of the cycle, all four feet down.
    propelling = np.abs(body) > 1e-12
    assert propelling.mean() == pytest.approx(1 - 4 * (1 - p.beta), abs=4 / n)
    four_down = in_air == 0
    assert np.all((four_down | np.roll(four_down, -1))[propelling])


# ---------------------------------------------------------------------------------------
# Valid parameters stay inside the workspace
# ---------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(p=gait_params(), seed=st.integers(0, 2**32 - 1))
def test_foot_targets_stay_inside_the_leg_limit(p, seed):
    t = np.random.default_rng(seed).uniform(-2 * p.period_s, 3 * p.period_s, size=500)
    t = np.concatenate([t, [lift_time(p, leg) + k * (1 - p.beta) * p.period_s / 8
                            for leg in range(4) for k in range(9)]])  # fmt: skip
    feet, contacts = leg_frame_targets(p, t)
    assert feet.shape == (len(t), 4, 3) and contacts.shape == (len(t), 4)
    assert np.all(within_leg_limit(feet))
    lo = min(p.xs_mm, p.xg_mm) - 1e-9
    hi = max(p.xs_mm, p.xg_mm) + 1e-9
    assert np.all((feet[..., 0] >= lo) & (feet[..., 0] <= hi))
    np.testing.assert_allclose(feet[..., 2][contacts], p.zn_mm)
    # periodic
    again, _ = leg_frame_targets(p, t + 3 * p.period_s)
    np.testing.assert_allclose(again, feet, atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(p=gait_params())
def test_joint_trajectory_stays_inside_the_joint_limits(p):
    dt = p.period_s / 60
    q, contacts = joint_trajectory(p, dt)
    n = int(round(p.period_s / dt))
    assert q.shape == (n, 4, 3) and contacts.shape == (n, 4)
    assert np.all(within_joint_limits(q))
    assert np.all(q[..., 2] > 0)  # knee back
    feet, _ = foot_trajectory(p, dt)
    np.testing.assert_allclose(foot_positions(q), feet, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(p=gait_params())
def test_no_jumps_between_samples(p):
    """Continuity everywhere: a step between samples is bounded by the steepest slope."""
    n = 4000
    dt = p.period_s / n
    feet, _ = leg_frame_targets(p, np.arange(n + 1) * dt)
    tm = (1 - p.beta) * p.period_s
    span = max(abs(p.xg_mm - p.xs_mm), abs(p.yg_mm - p.ys_mm), p.zm_mm)
    # transfer: eqs. 29-31 ramp at 4·span/Tm (the ellipse at π/2·span/Tm); support: the
    # stroke over β·T (continuous) or over the two propulsion phases (discontinuous)
    support_time = p.beta if p.gait == "continuous" else 1 - 4 * (1 - p.beta)
    slope = 4 * span / tm + span / (support_time * p.period_s)
    assert np.abs(np.diff(feet, axis=0)).max() <= slope * dt * (1 + 1e-6) + 1e-9


def test_foot_trajectory_in_the_body_frame():
    p = CONT
    feet, contacts = foot_trajectory(p, 0.034)
    assert feet.shape == (round(2.0 / 0.034), 4, 3)
    mm, _ = leg_frame_targets(p, np.arange(len(feet)) * 0.034)
    for i, leg in enumerate(LEGS):
        hip = leg.hip_position()
        np.testing.assert_allclose(feet[:, i, 0], hip[0] + mm[:, i, 0] / 1000, atol=1e-12)
        np.testing.assert_allclose(feet[:, i, 2], -mm[:, i, 2] / 1000, atol=1e-12)
        np.testing.assert_allclose(feet[:, i, 1], leg_frame_to_body(mm[:, i], leg)[:, 1])
    np.testing.assert_allclose(feet[..., 2][contacts], -0.100)


# ---------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------
# The allowed ranges, typed from the vendor's LEG_LIMIT (mm) and the gait's design notes.
RANGES = {
    "xs_mm": (-35, 35),
    "xg_mm": (-35, 35),
    "ys_mm": (-18, 18),
    "yg_mm": (-18, 18),
    "zn_mm": (75, 115),
    "zm_mm": (0, 40),
    "beta": (0.5, 0.95),
    "period_s": (0.16, 8.0),  # 8 samples of the fastest 20 ms sample period
}


def _valid_base(field: str, value: float) -> GaitParams:
    """Default parameters, adjusted so that ``field = value`` is the only possible fault."""
    base = GaitParams()
    if field == "zm_mm":
        base = base.replace(zn_mm=115.0)
    if field == "zn_mm":
        base = base.replace(zm_mm=0.0)
    return base


@pytest.mark.parametrize("field", sorted(RANGES))
def test_every_field_is_range_checked_and_named(field):
    lo, hi = RANGES[field]
    base = _valid_base(field, lo)
    assert getattr(base.replace(**{field: float(lo)}), field) == lo  # both ends allowed
    assert getattr(base.replace(**{field: float(hi)}), field) == hi
    width = hi - lo
    for bad in (lo - 0.01 * width, hi + 0.01 * width, math.nan, math.inf, -math.inf):
        with pytest.raises(ParameterError, match=field) as info:
            base.replace(**{field: bad})
        assert field in info.value.cause and info.value.fix
    for bad in ("1.0", None, True, [1.0]):
        with pytest.raises(ParameterError, match=field):
            base.replace(**{field: bad})


def test_choices_and_cross_field_rules_are_named():
    with pytest.raises(ParameterError, match="gait"):
        GaitParams(gait="trot")
    with pytest.raises(ParameterError, match="shape"):
        GaitParams(shape="square")
    # a lift above the leg limit's top z = 75 mm
    with pytest.raises(ParameterError, match="zm_mm"):
        GaitParams(zn_mm=90.0, zm_mm=16.0)
    assert GaitParams(zn_mm=90.0, zm_mm=15.0).zm_mm == 15.0
    # four transfers of (1 - β)T leave no time for the body in a discontinuous gait
    with pytest.raises(ParameterError, match="beta"):
        GaitParams(gait="discontinuous", beta=0.75)
    with pytest.raises(ParameterError, match="unknown gait parameter 'speed'"):
        GaitParams.from_dict({"speed": 1.0})


def test_derived_quantities():
    p = GaitParams(xs_mm=-30, xg_mm=30, beta=0.8, period_s=2.0)
    assert p.stroke_mm == 60
    assert p.direction == 1.0
    assert p.stride_m == pytest.approx(0.060 / 0.8)  # eq. 13
    assert p.transfer_time_s == pytest.approx(0.4)
    assert p.kinematic_speed_mps == pytest.approx(0.075 / 2.0)
    assert p.theoretical_lsm_m == pytest.approx((0.8 - 0.75) * 0.060 / 4)  # eq. 14
    back = p.replace(xs_mm=30, xg_mm=-30)
    assert back.direction == -1.0 and back.kinematic_speed_mps == pytest.approx(-0.0375)
    d = p.replace(gait="discontinuous")
    assert d.stride_m == pytest.approx(0.060)
    assert d.theoretical_lsm_m == pytest.approx(0.015)  # eq. 16
    assert GaitParams.from_dict(p.to_dict()) == p
    assert GaitParams.from_dict({"xs_mm": -10, "period_s": 2}).period_s == 2.0


def test_from_foot_speeds_eqs18_to_20():
    h, rx, vx, vz = 0.015, 0.050, 0.1, 0.05
    t_t = 2 * h / vz + rx / vx  # eq. 19: 1.1 s
    cont = GaitParams.from_foot_speeds(vx, vz, xs_mm=-25, xg_mm=25, zm_mm=15, beta=0.8)
    assert cont.period_s == pytest.approx(t_t / (1 - 0.8))  # eq. 20
    assert cont.transfer_time_s == pytest.approx(t_t)
    disc = GaitParams.from_foot_speeds(
        vx, vz, xs_mm=-25, xg_mm=25, zm_mm=15, gait="discontinuous", beta=0.8
    )
    t_d = (8 * h * vx + 5 * rx * vz) / (vx * vz)  # eq. 18: 4.9 s
    assert disc.period_s == pytest.approx(t_d)
    assert disc.beta == pytest.approx(1 - t_t / t_d)
    assert disc.transfer_time_s == pytest.approx(t_t)  # each foot in the air for t_t
    # the two body-propulsion phases together take Rx/Vx
    assert (1 - 4 * (1 - disc.beta)) * disc.period_s == pytest.approx(rx / vx)
    with pytest.raises(ParameterError, match="period_s"):
        GaitParams.from_foot_speeds(0.005, 0.005, xs_mm=-25, xg_mm=25, zm_mm=15)


def test_sample_times():
    p = GaitParams(period_s=1.0)
    np.testing.assert_allclose(sample_times(p, 0.25), [0, 0.25, 0.5, 0.75])
    assert len(sample_times(p.replace(period_s=4.0), 0.034)) == 118
    for bad in (0.0, -0.1, math.nan):
        with pytest.raises(ParameterError, match="sample period"):
            sample_times(p, bad)
