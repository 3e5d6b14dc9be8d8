"""Heading hold's PI (numpy on the Pi): against a hand-computed sequence, and closing the
loop on a plant that drifts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dogzilla_gait.deploy.steering.heading import HeadingGains, HeadingHold, wrap_deg

GAINS = HeadingGains(kp_per_s=1.0, ki_per_s2=0.5, max_radps=0.3, step_radps=0.05, slew_steps=2)
ROOM = (-1.0, 1.0)
CYCLE_S = 0.4


@pytest.mark.parametrize(
    "angle, wrapped",
    [(0.0, 0.0), (190.0, -170.0), (-190.0, 170.0), (540.0, -180.0), (179.0, 179.0)],
)
def test_heading_errors_wrap_to_plus_minus_180(angle, wrapped):
    assert wrap_deg(angle) == pytest.approx(wrapped)


def test_the_reference_is_the_commanded_yaw_rate_integrated():
    hold = HeadingHold(GAINS)
    hold.start(10.0)
    hold.advance(0.5, 2.0)  # 1 rad = 57.2958 deg
    assert hold.reference_deg == pytest.approx(67.2958, abs=1e-4)
    hold.advance(-1.0, math.pi)  # -180 deg, wrapped
    assert hold.reference_deg == pytest.approx(-112.7042, abs=1e-4)


def test_the_pi_follows_a_hand_computed_sequence():
    hold = HeadingHold(GAINS)
    hold.start(0.0)
    # 1: 10 deg left of the reference: e = -0.174533 rad; e dt = -0.069813;
    #    u = -0.174533 + 0.5 (-0.069813) = -0.209440, slewed to -0.1 (2 steps of 0.05):
    #    held at a limit, so the integral stays 0
    assert hold.update(10.0, CYCLE_S, ROOM) == pytest.approx(-0.10)
    assert hold.integral_rad_s == 0.0
    # 2: 5 deg: e = -0.087266; integral -0.034907; u = -0.087266 - 0.017453 = -0.104720,
    #    quantised to -0.10 (off by 0.0047 < half a step: not held, the integral grows)
    assert hold.update(5.0, CYCLE_S, ROOM) == pytest.approx(-0.10)
    assert hold.integral_rad_s == pytest.approx(-0.034907, abs=1e-6)
    # 3: on the reference: u = 0.5 (-0.034907) = -0.017453 -> the nearest level, 0
    assert hold.update(0.0, CYCLE_S, ROOM) == pytest.approx(0.0)
    # 4: 30 deg right (e = +0.523599): u = 0.523599 + 0.5 (-0.034907 + 0.209440) = 0.610865,
    #    slewed to +0.10 from 0
    assert hold.update(-30.0, CYCLE_S, ROOM) == pytest.approx(0.10)
    # 5, 6: still 30 deg: +0.2, then +0.3 (the max), never more
    assert hold.update(-30.0, CYCLE_S, ROOM) == pytest.approx(0.20)
    assert hold.update(-30.0, CYCLE_S, ROOM) == pytest.approx(0.30)
    assert hold.update(-30.0, CYCLE_S, ROOM) == pytest.approx(0.30)
    # without a reading the correction is kept
    assert hold.update(None, CYCLE_S, ROOM) == pytest.approx(0.30)


def test_the_correction_stays_inside_the_room_the_table_leaves():
    hold = HeadingHold(GAINS)
    hold.start(0.0)
    for _ in range(5):
        out = hold.update(-45.0, CYCLE_S, (-1.0, 0.12))
    assert out == pytest.approx(0.10)  # the last level below 0.12


def _simulate(hold, cycles=40, drift_radps=-0.08):
    """A robot whose yaw rate is the command plus a drift (a pull off its heading)."""
    yaw = 0.0
    if hold is not None:
        hold.start(0.0)
    correction = 0.0
    for _ in range(cycles):
        yaw += math.degrees((correction + drift_radps) * CYCLE_S)
        if hold is not None:
            hold.advance(0.0, CYCLE_S)
            correction = hold.update(yaw, CYCLE_S, ROOM)
    return yaw


def test_heading_hold_cancels_a_steady_pull():
    free = _simulate(None)
    held = _simulate(HeadingHold(GAINS))
    assert free == pytest.approx(-73.3, abs=0.1)  # 40 cycles of 0.4 s at -0.08 rad/s
    assert abs(held) < 2.0  # the integral takes out the steady pull
    levels = np.array(GAINS.levels(*ROOM))
    assert levels.min() == pytest.approx(-0.3) and levels.max() == pytest.approx(0.3)
