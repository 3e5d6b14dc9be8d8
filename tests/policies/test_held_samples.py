"""The zero-order hold's sample times against exact integer arithmetic."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from dogzilla_gait.policies.gait import held_sample_times


@pytest.mark.parametrize(
    "n_steps, step, hold",
    [(300, "0.002", "0.02"), (250, "0.002", "0.034"), (7, "0.01", "0.01"), (41, "0.003", "0.02")],
)
def test_every_step_holds_the_last_sample_before_it(n_steps, step, hold):
    step_s, hold_s = Fraction(step), Fraction(hold)
    # step k holds the sample at the largest multiple of the hold not after k·step
    exact = [(k * step_s // hold_s) * hold_s for k in range(n_steps)]
    times, index = held_sample_times(n_steps, float(step_s), float(hold_s))
    assert len(index) == n_steps
    np.testing.assert_allclose(times[index], [float(t) for t in exact], atol=1e-12)
    distinct = sorted(set(exact))
    assert len(times) == len(distinct)  # each held time once
    np.testing.assert_allclose(times, [float(t) for t in distinct], atol=1e-12)
