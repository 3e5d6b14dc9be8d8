"""The per-step mean of commands sent at arbitrary times (the servo fit's replay input)."""

from __future__ import annotations

import numpy as np

from dogzilla_gait.envs.servo_ctrl import step_mean_ctrl


def _fine_mean(cmd_t, cmd_q, prior, step_t, dt, delay_s, per_step=4000):
    """The same means by brute force: the delayed staircase sampled densely in each step."""
    out = np.empty((len(step_t), len(prior)))
    for k, t in enumerate(step_t):
        tau = t + (np.arange(per_step) + 0.5) * dt / per_step
        for j, d in enumerate(delay_s):
            i = np.searchsorted(cmd_t, tau - d, "right") - 1
            out[k, j] = np.where(i >= 0, cmd_q[np.maximum(i, 0), j], prior[j]).mean()
    return out


def test_step_mean_is_the_mean_of_the_delayed_commands_over_each_step():
    rng = np.random.default_rng(3)
    cmd_t = np.sort(rng.uniform(0.0, 0.1, 12))
    cmd_q = rng.normal(size=(12, 3))
    prior = rng.normal(size=3)
    step_t = np.arange(-0.004, 0.13, 0.002)
    delay_s = np.array([0.0, 0.0031, 0.0175])
    got = step_mean_ctrl(cmd_t, cmd_q, prior, step_t, 0.002, delay_s)
    want = _fine_mean(cmd_t, cmd_q, prior, step_t, 0.002, delay_s)
    # The dense sampling resolves a step to 1/4000: an error of 2.5e-4 of a jump at most.
    np.testing.assert_allclose(got, want, atol=2e-3)


def test_step_mean_moves_continuously_with_the_delay():
    # One jump of 1 rad at t = 0: a step that the delayed jump enters a quarter of the way
    # in holds 3/4 of it; on the whole-step grid it would hold all of it or nothing.
    cmd_t, cmd_q, prior = np.array([0.0]), np.array([[1.0]]), np.array([0.0])
    row = step_mean_ctrl(cmd_t, cmd_q, prior, np.array([0.010]), 0.002, np.array([0.0105]))
    assert abs(row[0, 0] - 0.75) < 1e-9
