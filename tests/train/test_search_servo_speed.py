"""The search rejects a gait deploy would refuse, before simulating it."""

from __future__ import annotations

import math

import optuna

from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.train.search import servo_speed_gate

# The flat trot of tests/policies/test_servo_speed.py: at T = 0.32 s its carry turns a
# joint about 20 deg per 20 ms sample (by hand), the servos follow 12 deg.
FLAT_SWING = dict(xs_mm=-30.0, xg_mm=30.0, zn_mm=100.0, zm_mm=0.0, beta=0.5, phase_order="trot")


def test_a_gait_faster_than_the_servos_scores_below_a_fall_without_a_rollout():
    env = DogzillaGaitEnv(control_period_s=0.02, phase_order="trot")
    try:
        trial = optuna.trial.FixedTrial({})
        fast = servo_speed_gate(trial, env, GaitParams(period_s=0.32, **FLAT_SWING))
        assert fast is not None and fast < -env.worst_cycle_cost - env.fall_penalty
        excess = trial.user_attrs["servo_speed_excess"]
        assert 0.3 < excess < 1.0  # about 20 / 12 - 1 by hand
        assert trial.user_attrs["sim_s"] == 0.0 and env.last_rollout is None
        # the same swing four times slower is scored by the rollout as before
        assert servo_speed_gate(trial, env, GaitParams(period_s=1.28, **FLAT_SWING)) is None
        # a worse excess scores worse, so the sampler is led back to feasible gaits
        faster = servo_speed_gate(trial, env, GaitParams(period_s=0.2, **FLAT_SWING))
        assert faster is not None and faster < fast and math.isfinite(faster)
    finally:
        env.close()


def test_the_pareto_front_excludes_a_gait_faster_than_the_servos_before_simulating_it():
    from dogzilla_gait.train.pareto import servo_speed_exclusion

    reason = servo_speed_exclusion(GaitParams(period_s=0.32, **FLAT_SWING), 0.02)
    assert reason is not None and reason.startswith("servo speed")
    # about 20 / 12 - 1 = 67 % by hand (the flat trot above)
    percent = int(reason.split("turn ")[1].split(" %")[0])
    assert 30 < percent < 100
    assert servo_speed_exclusion(GaitParams(period_s=1.28, **FLAT_SWING), 0.02) is None
