"""Fast gaits in the env: the trot, short periods, the realism gate, the convergence check."""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.errors import ParameterError

FL, FR, RL, RR = range(4)


# ---------------------------------------------------------------------------------------
# Gait space: the trot and periods down to 8 control periods
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("control_period_s, shortest_s", [(0.02, 0.16), (0.025, 0.2)])
def test_period_action_starts_at_eight_control_periods(control_period_s, shortest_s):
    env = DogzillaGaitEnv(
        action_fields=("xs_mm", "period_s"), control_period_s=control_period_s, max_cycles=2
    )
    try:
        assert env.action_to_params(np.array([0.0, -1.0])).period_s == pytest.approx(shortest_s)
        assert env.action_to_params(np.array([0.0, 1.0])).period_s == pytest.approx(1.2)
        env.reset(seed=0)
        if shortest_s > 0.16:  # below 0.16 s GaitParams itself refuses the period
            with pytest.raises(ParameterError, match="at least 8"):
                env.step_params(env.base_params.replace(period_s=shortest_s * 0.9))
    finally:
        env.close()


def test_trot_is_a_config_option_and_plans_diagonal_pairs():
    env = DogzillaGaitEnv(phase_order="trot", beta=0.5, period_s=0.4, max_cycles=2)
    try:
        assert env.base_params.phase_order == "trot"
        env.reset(seed=0)
        _, _, terminated, _, info = env.step_params(env.base_params)
        planned = info["planned_contacts"]
        np.testing.assert_array_equal(planned[:, FL], planned[:, RR])
        np.testing.assert_array_equal(planned[:, FR], planned[:, RL])
        np.testing.assert_array_equal(planned[:, FL], ~planned[:, FR])  # β = 1/2
        assert not terminated and np.isfinite(info["speed_mps"])
    finally:
        env.close()
