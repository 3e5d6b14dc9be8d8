"""``bench env`` compares like with like: the bare loop ends where the env ends."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from dogzilla_gait.envs.commands import _time_env  # noqa: E402
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv  # noqa: E402
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv  # noqa: E402


@pytest.mark.parametrize(
    "make, steps",
    [(lambda: DogzillaGaitEnv(max_cycles=10**9), 3), (lambda: DogzillaResidualEnv(), 40)],
)
def test_the_bare_loop_replays_the_envs_physics_step_by_step(make, steps):
    env = make()
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    result = _time_env(env, steps, action, repeats=2)
    # interleaved step by step, the raw MjData reaches the env's state (to rounding: the
    # env steps in MuJoCo's rollout or in one multi-step call): the same physics was timed
    # on both sides, and a robot that walked, not one standing still
    assert result["final_qpos_gap"] < 1e-9
    assert abs(env.data.qpos[0]) > 1e-4
    assert len(result["ratios"]) == 2 and all(r > 0 for r in result["ratios"])
    assert result["physics_steps"] >= steps * 10  # at least a 20 ms tick of 2 ms steps each
