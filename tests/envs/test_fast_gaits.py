"""Fast gaits in the env: the trot, short periods, the realism gate, the convergence check."""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait.envs import realism
from dogzilla_gait.envs.evaluate import evaluate_params
from dogzilla_gait.envs.gait_env import REWARD_TERMS, DogzillaGaitEnv
from dogzilla_gait.envs.model import SimOptions
from dogzilla_gait.errors import ConfigError, ParameterError
from dogzilla_gait.policies.gait import GaitParams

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


# ---------------------------------------------------------------------------------------
# Realism gate
# ---------------------------------------------------------------------------------------
# A gait that steps without sliding in the nominal world (measured 3.5 mm slip per stance,
# 0.063 m/s against 0.067 m/s kinematic), and a world where its feet skate (friction 0.1).
STEPPING = GaitParams(xs_mm=-10, xg_mm=10, zn_mm=100, zm_mm=15, beta=0.75, period_s=0.4)
ICE = SimOptions(
    randomize=True,
    foot_friction_range=(0.1, 0.1),
    mass_scale_range=(1.0, 1.0),
    kp_scale_range=(1.0, 1.0),
    kv_scale_range=(1.0, 1.0),
    latency_range_s=(0.04, 0.04),
)


def test_gate_limits_by_hand():
    limits = realism.RealismLimits()
    ok = {"mean_speed_mps": 0.11, "kinematic_speed_mps": 0.10, "foot_slip_mm": 5.0}
    assert realism.violations(ok, limits) == ()  # both exactly at the limit
    fast = dict(ok, mean_speed_mps=0.132)  # 0.022 m/s over the 0.11 m/s limit
    assert realism.excesses(fast, limits)["speed_excess"] == pytest.approx(0.2)
    slipping = dict(ok, foot_slip_mm=7.5)
    assert realism.excesses(slipping, limits)["foot_slip"] == pytest.approx(0.5)
    broken = dict(ok, termination_reasons=["mujoco_warning:mjWARN_BADQACC"])
    assert realism.violations(broken, limits) == ("mujoco_warning",)
    everything = dict(fast, foot_slip_mm=7.5, termination_reasons=["nan_state"])
    assert realism.violations(everything) == ("speed_excess", "foot_slip", "mujoco_warning")
    assert realism.cost(everything) == pytest.approx(0.2 + 0.5 + 1.0)
    with pytest.raises(ConfigError, match="slip_mm"):
        realism.RealismLimits(slip_mm=0.0)


@pytest.mark.parametrize("world, failed", [({}, ()), ({"randomize": True}, ("foot_slip",))])
def test_gait_that_slips_is_rejected_and_a_stepping_one_is_not(world, failed):
    env = DogzillaGaitEnv(randomize_options=ICE, **world)
    try:
        metrics = evaluate_params(env, STEPPING, 0.06, cycles=6)
    finally:
        env.close()
    assert realism.violations(metrics) == failed
    if failed:
        assert metrics["foot_slip_mm"] > 10.0  # skating, not a borderline case


def test_realism_reward_term_penalises_slip_and_the_reward_is_the_sum():
    terms_seen = {}
    for name, world in (("nominal", {}), ("ice", {"randomize": True})):
        env = DogzillaGaitEnv(realism_weight=2.0, randomize_options=ICE, **world)
        try:
            env.reset(seed=0)
            for _ in range(3):
                _, reward, _, _, info = env.step_params(STEPPING)
            assert reward == pytest.approx(sum(info[f"reward_{k}"] for k in REWARD_TERMS))
            # the term from the cycle's own numbers: slip over 5 mm, speed over 1.1 x kinematic
            slip = max(info["foot_slip_mm"] / 5.0 - 1.0, 0.0)
            limit = 1.1 * info["kinematic_speed_mps"]
            speed = max(abs(info["speed_mps"]) - limit, 0.0) / limit
            assert info["reward_realism"] == pytest.approx(-2.0 * (slip + speed))
            terms_seen[name] = info["reward_realism"]
        finally:
            env.close()
    assert terms_seen["nominal"] == 0.0
    assert terms_seen["ice"] < -2.0
    off = DogzillaGaitEnv()  # off by default
    try:
        off.reset(seed=0)
        assert off.step_params(STEPPING)[4]["reward_realism"] == 0.0
    finally:
        off.close()


class _Trial:
    def __init__(self) -> None:
        self.user_attrs: dict = {}

    def set_user_attr(self, key, value) -> None:
        self.user_attrs[key] = value


@pytest.mark.parametrize("world, rejected", [({}, False), ({"randomize": True}, True)])
def test_search_objective_rejects_a_slipping_gait(world, rejected):
    from dogzilla_gait.train.search import realism_gate, score_params

    env = DogzillaGaitEnv(randomize_options=ICE, **world)
    try:
        infos: list = []
        value, _, fell = score_params(env, STEPPING, 0.06, 4, 1, 0, infos)
        assert len(infos) == 3 and not fell
        trial = _Trial()
        gated = realism_gate(trial, env, infos, value)
    finally:
        env.close()
    if rejected:
        assert gated == -env.fall_penalty
        assert trial.user_attrs["realism_violations"] == ["foot_slip"]
    else:
        assert gated == value and not trial.user_attrs
