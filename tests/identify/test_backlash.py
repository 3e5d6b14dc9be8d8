"""Why the servo family has no gear-gap parameter on the ctrl path.

A gear gap of width ``b`` between the motor and the output, put on the target the servo
follows, is a play operator of half-width ``b / 2`` behind the slew limit (the motor
slews across the gap before the output moves). The deadband already is a play operator
there, and plays from one start add: a play of half-width ``a`` after one of ``d`` is
the play of ``a + d``. A gap on that path therefore changes nothing the fitted deadband
cannot, and no read-back could tell the two apart: ``fit`` would find their sum only.
These tests check that property on the replay's ctrl path against the play's own
definition, not against the code's output.
"""

from __future__ import annotations

import numpy as np

from dogzilla_gait.envs.servo_ctrl import deadband_ctrl, rate_limit_ctrl


def _play(x: np.ndarray, half_width: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """The play operator by its definition, one row at a time."""
    out, y = np.empty_like(x), initial.copy()
    for t in range(len(x)):
        y = np.minimum(np.maximum(y, x[t] - half_width), x[t] + half_width)
        out[t] = y
    return out


def test_a_gap_behind_the_deadband_is_the_deadband_widened_by_half_the_gap():
    rng = np.random.default_rng(4)
    # Slewed targets: a random walk through reversals of every size, 12 servos.
    target = rate_limit_ctrl(
        np.cumsum(rng.normal(0.0, 0.006, (4000, 12)), axis=0), 0.002, 10.5, np.zeros(12)
    )
    deadband = rng.uniform(0.0, 0.018, 12)
    half_gap = rng.uniform(0.0025, 0.013, 12)  # the bench robots' gaps, 5-26 mrad
    initial = rng.uniform(-0.004, 0.004, 12)
    through_both = _play(deadband_ctrl(target, deadband, initial), half_gap, initial)
    widened = deadband_ctrl(target, deadband + half_gap, initial)
    np.testing.assert_allclose(through_both, widened, rtol=0, atol=1e-12)
    # ... and the gap is not nothing: it moves the target the servo follows by mrad.
    assert np.abs(through_both - deadband_ctrl(target, deadband, initial)).max() > 2e-3


def test_the_replays_deadband_is_the_play_operator():
    rng = np.random.default_rng(8)
    x = np.cumsum(rng.normal(0.0, 0.01, (500, 12)), axis=0)
    band = rng.uniform(0.0, 0.02, 12)
    start = rng.uniform(-0.01, 0.01, 12)
    np.testing.assert_allclose(deadband_ctrl(x, band, start), _play(x, band, start), atol=1e-15)
