"""Gait theory (thesis eqs. 13-28, listing 13) against numbers worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dogzilla_gait.policies import gait_theory as theory

# A worked example: step height h = 15 mm, stroke Rx = 70 mm, foot speeds Vx = 0.1 m/s,
# Vz = 0.05 m/s. By hand: lift + place 2h/Vz = 0.6 s, forward Rx/Vx = 0.7 s.
H, RX, VX, VZ = 0.015, 0.070, 0.1, 0.05
T_TRANSFER = 1.3  # eq. 19: 0.6 + 0.7
T_D = 5.9  # eq. 18: 4 · 1.3 + 0.7


def test_stride_eq13():
    assert theory.stride_length(0.07, 0.75) == pytest.approx(0.07 / 0.75)
    assert theory.stride_length(0.06, 0.5) == pytest.approx(0.12)
    np.testing.assert_allclose(theory.stride_length(0.08, np.array([0.8, 1.0])), [0.1, 0.08])


def test_longitudinal_margins_eqs14_to_16():
    # eq. 14: (β - 3/4) Rx / 4
    assert theory.lsm_continuous(0.875, 0.08) == pytest.approx(0.0025)
    assert theory.lsm_continuous(0.75, 0.08) == pytest.approx(0.0)
    assert theory.lsm_continuous(0.5, 0.08) == pytest.approx(-0.005)  # not statically stable
    # eq. 15: normalised by the stroke
    assert theory.lsm_continuous_normalised(0.875) == pytest.approx(0.03125)
    assert theory.lsm_continuous_normalised(0.875, 0.3) == pytest.approx(0.03125)
    # eq. 16: Rx / 4, whatever β
    assert theory.lsm_discontinuous(0.08) == pytest.approx(0.02)


def test_periods_eqs17_to_20():
    assert theory.transfer_time(H, RX, VX, VZ) == pytest.approx(T_TRANSFER)
    # eq. 17 with t_L = t_P = h/Vz, t_F = Rx/Vx and two propulsions of Rx/2 at Vx
    t_l = t_p = H / VZ
    t_f = RX / VX
    t_bp = (RX / 2) / VX
    assert 4 * (t_l + t_f + t_p) + 2 * t_bp == pytest.approx(T_D)
    assert theory.period_discontinuous(H, RX, VX, VZ) == pytest.approx(T_D)
    # eq. 18 closed form
    assert (8 * H * VX + 5 * RX * VZ) / (VX * VZ) == pytest.approx(T_D)
    # eq. 20
    assert theory.period_continuous(H, RX, VX, VZ, 0.75) == pytest.approx(5.2)
    assert theory.period_continuous(H, RX, VX, VZ, 0.5) == pytest.approx(2.6)


def test_eq21_compared_with_eqs18_and_20():
    """Eq. 21 claims T_D = T_C at β = 3/4 for the same foot path.

    Typed out, eq. 20 at β = 3/4 gives T_C = 4 t_t, and eq. 18 gives T_D = 4 t_t + Rx/Vx:
    the two body-propulsion phases make the discontinuous cycle longer by Rx/Vx. What does
    hold is T_D = T_C at the discontinuous gait's own duty factor β_D = 1 - t_t/T_D (each
    foot is in the air for t_t per cycle), which is above 3/4, and T_D → T_C(3/4) as the
    propulsion time Rx/Vx becomes small against the transfers.
    """
    t_c = theory.period_continuous(H, RX, VX, VZ, 0.75)
    t_d = theory.period_discontinuous(H, RX, VX, VZ)
    assert t_c == pytest.approx(4 * T_TRANSFER)
    assert t_d - t_c == pytest.approx(RX / VX)
    beta_d = 1 - T_TRANSFER / T_D
    assert beta_d > 0.75
    assert theory.period_continuous(H, RX, VX, VZ, beta_d) == pytest.approx(t_d)
    # The propulsion term vanishes against slow lifts: the ratio tends to 1.
    slow_lift = theory.period_discontinuous(H, RX, VX, 1e-4)
    assert slow_lift / theory.period_continuous(H, RX, VX, 1e-4, 0.75) == pytest.approx(1, abs=1e-3)


def test_speeds_eqs22_23_hand_values():
    v_c = theory.speed_continuous(H, RX, VX, VZ, 0.75)
    v_d = theory.speed_discontinuous(H, RX, VX, VZ)
    assert v_c == pytest.approx((0.07 / 0.75) / 5.2)
    assert v_d == pytest.approx(0.07 / 5.9)
    assert v_c == pytest.approx(0.017948717948717947)
    assert v_d == pytest.approx(0.011864406779661017)


@settings(max_examples=200, deadline=None)
@given(
    h=st.floats(0.001, 0.05),
    rx=st.floats(0.005, 0.1),
    vx=st.floats(0.01, 2.0),
    vz=st.floats(0.01, 2.0),
    beta=st.floats(0.5, 0.99),
)
def test_speeds_match_the_closed_forms_of_eqs22_23(h, rx, vx, vz, beta):
    lam = rx / beta
    v_c = lam * (1 - beta) * vx * vz / (2 * h * vx + rx * vz)  # eq. 22
    v_d = rx * vx * vz / (8 * h * vx + 5 * rx * vz)  # eq. 23
    assert theory.speed_continuous(h, rx, vx, vz, beta) == pytest.approx(v_c, rel=1e-12)
    assert theory.speed_discontinuous(h, rx, vx, vz) == pytest.approx(v_d, rel=1e-12)
    t_c = (2 * h / vz + rx / vx) / (1 - beta)  # eqs. 19-20
    assert theory.period_continuous(h, rx, vx, vz, beta) == pytest.approx(t_c, rel=1e-12)


def test_speeds_with_equal_foot_speeds_and_k():
    """Figs. 16-18 set Vx = Vz = V and h = Rx/K: v_C = (1-β)V/(β(1+2/K)), v_D = V/(5+8/K)."""
    v, k = 1.0, 30.0
    rx = 0.07
    h = rx / k
    assert theory.speed_continuous(h, rx, v, v, 0.8) == pytest.approx(0.2 / 0.8 / (1 + 2 / k))
    # eq. 23 has no β in it: v_D depends on K alone, and tends to V/5 as K grows (flat steps)
    assert theory.speed_discontinuous(h, rx, v, v) == pytest.approx(1 / (5 + 8 / k))
    assert theory.speed_discontinuous(rx / 1e6, rx, v, v) == pytest.approx(0.2, rel=1e-5)


def test_fractional_function_eq28():
    assert theory.fractional(-0.25) == pytest.approx(0.75)
    assert theory.fractional(0.25) == pytest.approx(0.25)
    assert theory.fractional(1.25) == pytest.approx(0.25)
    assert theory.fractional(-1.75) == pytest.approx(0.25)
    assert theory.fractional(0.0) == 0.0
    np.testing.assert_allclose(theory.fractional(np.array([-0.5, 0.5, 2.0])), [0.5, 0.5, 0.0])


def test_leg_phases_eqs24_to_27():
    np.testing.assert_allclose(theory.leg_phases(0.75), [0.0, 0.5, 0.75, 0.25])
    np.testing.assert_allclose(theory.leg_phases(0.9), [0.0, 0.5, 0.9, 0.4])
    np.testing.assert_allclose(theory.leg_phases(0.6), [0.0, 0.5, 0.6, 0.1])
    # β < 1/2 takes F of a negative number: β - 1/2 = -0.2 -> 0.8
    np.testing.assert_allclose(theory.leg_phases(0.3), [0.0, 0.5, 0.3, 0.8])
    both = theory.leg_phases(np.array([0.75, 0.9]))
    np.testing.assert_allclose(both, [[0, 0.5, 0.75, 0.25], [0, 0.5, 0.9, 0.4]])


def _lift_order(indicators: np.ndarray):
    """Thesis leg numbers (1 FL, 2 FR, 3 RL, 4 RR) in the order they lift off."""
    n = len(indicators)
    lifts = []
    for leg in range(4):
        col = indicators[:, leg]
        k = next(k for k in range(n) if col[k - 1] and not col[k])
        lifts.append((k, leg + 1))
    return [leg for _, leg in sorted(lifts)]


def test_support_indicators_listing13_beta_075_n8_by_hand():
    # Leg 1: on the ground for 6 of 8 samples from t = 0; legs 2, 3, 4 delayed by
    # Φ·N = 4, 6 and 2 samples.
    expected = np.array(
        [
            [1, 1, 1, 1, 1, 1, 0, 0],  # 1 front-left
            [1, 1, 0, 0, 1, 1, 1, 1],  # 2 front-right
            [1, 1, 1, 1, 0, 0, 1, 1],  # 3 rear-left
            [0, 0, 1, 1, 1, 1, 1, 1],  # 4 rear-right
        ],
        dtype=bool,
    ).T
    got = theory.support_indicators(0.75, 8)
    assert got.dtype == bool and got.shape == (8, 4)
    assert np.array_equal(got, expected)
    assert _lift_order(got) == [4, 2, 3, 1]  # the thesis' event sequence


def test_support_indicators_beta_0875_n16():
    got = theory.support_indicators(0.875, 16)
    lifted = {leg: np.flatnonzero(~got[:, leg]).tolist() for leg in range(4)}
    # leg 1 lifts at 14; delays 8, 14, 6 samples
    assert lifted == {0: [14, 15], 1: [6, 7], 2: [12, 13], 3: [4, 5]}
    np.testing.assert_allclose(got.mean(axis=0), 0.875)
    assert _lift_order(got) == [4, 2, 3, 1]
    # never more than one foot in the air: a statically stable wave gait
    assert (~got).sum(axis=1).max() == 1


def test_support_indicators_with_given_phases():
    got = theory.support_indicators(0.5, 4, phases=[0.0, 0.5, 0.5, 0.0])  # a trot
    expected = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [0, 0, 1, 1], [1, 1, 0, 0]], dtype=bool).T
    assert np.array_equal(got, expected)
