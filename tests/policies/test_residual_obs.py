"""The residual policy's pure parts: observation builder, wire delay, action, TG table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dogzilla_gait.policies import residual as residual_policy
from dogzilla_gait.policies import residual_obs
from dogzilla_gait.policies.gait import GaitParams, leg_frame_targets
from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM


def test_wire_delay_returns_the_reading_the_configured_ticks_old():
    for ticks in (0, 1, 3):
        line = residual_obs.WireDelay(ticks, np.array([-1.0]))
        out = [float(line.push(np.array([float(k)]))[0]) for k in range(8)]
        assert out == [-1.0] * ticks + [float(k) for k in range(8 - ticks)]


def test_wire_delay_refuses_a_negative_or_fractional_delay():
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError):
            residual_obs.WireDelay(bad, np.zeros(2))


def test_observation_entries_by_hand():
    obs = residual_obs.residual_observation(
        np.array([10.0, -5.0]), np.array([8.0, -5.0]), 0.02, 0.1, 0.25, np.array([0.5, -1.0])
    )
    roll, pitch = math.radians(10.0), math.radians(-5.0)
    roll_rate = math.radians(2.0) / 0.02
    expected = [roll / 0.5, pitch / 0.5, roll_rate / 2.0, 0.0, 0.1 / 0.2, 1.0, 0.0, 0.5, -1.0]
    np.testing.assert_allclose(obs, np.array(expected, dtype=np.float32), atol=1e-6)
    assert obs.dtype == np.float32
    names = [f[0] for f in residual_obs.observation_layout(("a", "b"))]
    assert len(names) == len(obs) and names[-2:] == ["prev_action_a", "prev_action_b"]


def test_observation_is_vectorised_over_ticks():
    rng = np.random.default_rng(0)
    imu, prev = rng.normal(0, 5, (6, 2)), rng.normal(0, 5, (6, 2))
    phase, action = rng.uniform(0, 3, 6), rng.uniform(-1, 1, (6, 4))
    servos = rng.normal(0, 1, (6, 12))
    batch = residual_obs.residual_observation(imu, prev, 0.02, 0.15, phase, action, servos)
    rows = [
        residual_obs.residual_observation(
            imu[i], prev[i], 0.02, 0.15, phase[i], action[i], servos[i]
        )
        for i in range(6)
    ]
    np.testing.assert_array_equal(batch, np.array(rows))
    assert batch.shape == (6, 7 + 4 + 12)


def test_a_nan_reading_stays_nan_and_large_values_are_clipped():
    obs = residual_obs.residual_observation(
        np.array([np.nan, 1e6]), np.zeros(2), 0.02, 0.1, 0.0, np.zeros(1)
    )
    assert math.isnan(obs[0]) and obs[1] == residual_obs.OBS_BOUND


def test_action_layout_and_split():
    act = residual_policy.ResidualAction((10.0, 0.0, 5.0), 0.2)
    assert act.names[:2] == ("FL_dx_mm", "FL_dz_mm") and act.names[-1] == "phase_rate"
    assert act.size == 9
    a = np.zeros(9)
    a[0], a[3], a[-1] = 1.0, -1.0, 0.5  # FL dx +10, FR dz... index 3 is FR_dz
    residual, rate = act.split(a)
    assert residual[0, 0] == 10.0 and residual[1, 2] == -5.0 and rate == pytest.approx(0.1)
    assert residual[:, 1].tolist() == [0.0] * 4


def test_table_feet_match_the_step_function_at_any_phase():
    params = GaitParams(xs_mm=-20, xg_mm=20, zm_mm=20, beta=0.7, period_s=0.6, phase_order="trot")
    table = residual_policy.trajectory_table(params)
    phases = np.random.default_rng(1).uniform(0, 5, 200)
    exact, _ = leg_frame_targets(params, phases * params.period_s)
    got = np.array([residual_policy.table_feet(table, p) for p in phases])
    # Linear between samples 1/1024 of a cycle apart: off only beside a corner, and little.
    assert np.max(np.abs(got - exact)) < 0.5


def test_residual_feet_are_clipped_into_the_leg_limit():
    tg = np.tile([30.0, 0.0, 110.0], (4, 1))
    feet = residual_policy.residual_feet(tg, np.full((4, 3), 20.0))
    np.testing.assert_array_equal(feet[0], [35.0, 18.0, 115.0])
    assert np.all(feet <= LEG_LIMIT_MM[:, 1])


def test_phase_advances_by_the_tick_over_the_period():
    assert residual_policy.advance_phase(0.0, 0.02, 0.5, 0.0) == pytest.approx(0.04)
    assert residual_policy.advance_phase(0.5, 0.02, 0.5, -0.25) == pytest.approx(0.53)
