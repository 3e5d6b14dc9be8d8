"""Fast gaits in the env: the trot, short periods, the realism gate, the convergence check."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs import realism
from dogzilla_gait.envs.evaluate import evaluate_params
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.envs.gait_reward import REWARD_TERMS
from dogzilla_gait.envs.randomization import SimOptions
from dogzilla_gait.errors import ConfigError, ParameterError
from dogzilla_gait.evaluation import convergence, top_speed
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import GaitFile, load_gait_file, save_gait_file

REPO = Path(__file__).resolve().parents[2]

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
    ok = {"mean_speed_mps": 0.11, "kinematic_speed_mps": 0.10, "contact_slip_mm": 5.0}
    assert realism.violations(ok, limits) == ()  # both exactly at the limit
    fast = dict(ok, mean_speed_mps=0.132)  # 0.022 m/s over the 0.11 m/s limit
    assert realism.excesses(fast, limits)["speed_excess"] == pytest.approx(0.2)
    slipping = dict(ok, contact_slip_mm=7.5)
    assert realism.excesses(slipping, limits)["foot_slip"] == pytest.approx(0.5)
    broken = dict(ok, termination_reasons=["mujoco_warning:mjWARN_BADQACC"])
    assert realism.violations(broken, limits) == ("mujoco_warning",)
    everything = dict(fast, contact_slip_mm=7.5, termination_reasons=["nan_state"])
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
        assert metrics["contact_slip_mm"] > 10.0  # skating, not a borderline case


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
            slip = max(info["contact_slip_mm"] / 5.0 - 1.0, 0.0)
            limit = 1.1 * info["kinematic_speed_mps"]
            speed = max(abs(info["speed_mps"]) - limit, 0.0) / limit
            # clipped at realism_cost_clip (default 3), so the worst cycle cost W bounds it
            assert info["reward_realism"] == pytest.approx(-2.0 * min(slip + speed, 3.0))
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
        # no better than a fall in the first scored cycle: W per cycle and the penalty
        assert gated == -env.worst_cycle_cost - env.fall_penalty
        assert trial.user_attrs["realism_violations"] == ["foot_slip"]
    else:
        assert gated == value and not trial.user_attrs


# ---------------------------------------------------------------------------------------
# Physics settings and the convergence check
# ---------------------------------------------------------------------------------------
def test_physics_settings_reach_the_model():
    env = DogzillaGaitEnv(physics_timestep_s=0.001, impratio=10.0, foot_radius_mm=7.0)
    try:
        assert env.dt == 0.001 and env.model.opt.timestep == 0.001
        assert env.model.opt.impratio == 10.0
        ids = consts.lookup_ids(env.model)
        np.testing.assert_allclose(env.model.geom_size[ids.foot_geoms, 0], 0.007)
    finally:
        env.close()
    options = SimOptions(physics_timestep_s=0.0005)
    env = DogzillaGaitEnv(randomize_options=options)
    try:
        assert env.dt == 0.0005
    finally:
        env.close()
    for bad in (0.0, 0.05, float("nan"), "fast"):
        with pytest.raises(ConfigError, match="physics_timestep_s"):
            DogzillaGaitEnv(physics_timestep_s=bad)
        with pytest.raises(ConfigError, match="physics_timestep_s"):
            SimOptions(physics_timestep_s=bad)
    with pytest.raises(ConfigError, match="foot_radius_mm"):
        DogzillaGaitEnv(foot_radius_mm=-1.0)


def _standing_height_m(**kwargs) -> float:
    env = DogzillaGaitEnv(settle_s=0.5, **kwargs)
    try:
        env.reset(seed=0)
        return float(env.data.qpos[2])
    finally:
        env.close()


def test_a_larger_foot_lifts_the_standing_body_by_the_radius_change():
    """MuJoCo's own contact: 2 mm more foot radius stands the base ~2 mm higher."""
    lift_m = _standing_height_m(foot_radius_mm=8.0) - _standing_height_m(foot_radius_mm=6.0)
    assert lift_m == pytest.approx(0.002, abs=0.0005)


def test_judge_by_hand():
    ref = {"mean_speed_mps": 0.100}
    rows = [
        ("a", {"mean_speed_mps": 0.104}),  # 4 %
        ("b", {"mean_speed_mps": 0.094}),  # 6 %
        ("c", {"mean_speed_mps": 0.100, "termination_reasons": ["mujoco_warning:x"]}),
    ]
    verdict = convergence.judge(ref, rows)
    assert [r["ok"] for r in verdict["variants"]] == [True, False, False]
    assert verdict["variants"][0]["change"] == pytest.approx(0.04)
    assert verdict["variants"][1]["change"] == pytest.approx(0.06)
    assert not verdict["trustworthy"]
    assert convergence.judge(ref, rows[:1])["trustworthy"]
    names = [name for name, _ in convergence.variants(0.002, 100.0, 6.0)]
    assert names == [
        "timestep 1 ms",
        "timestep 0.5 ms",
        "impratio 10",
        "impratio 1000",
        "foot radius 5 mm",
        "foot radius 7 mm",
    ]


def test_a_stable_gait_is_trustworthy():
    verdict = convergence.check_convergence(STEPPING, 0.06, cycles=6)
    assert verdict["trustworthy"], convergence.report_lines(verdict)
    assert verdict["baseline"] == {"timestep_s": 0.002, "impratio": 100.0, "foot_radius_mm": 6.0}


def test_a_gait_evaluated_at_a_huge_timestep_is_not():
    verdict = convergence.check_convergence(STEPPING, 0.06, {"physics_timestep_s": 0.01}, cycles=6)
    assert not verdict["trustworthy"]
    failed = {r["name"] for r in verdict["variants"] if not r["ok"]}
    assert {"timestep 1 ms", "timestep 0.5 ms"} <= failed


def _cli(*args, cwd):
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_convergence_and_evaluate_commands(tmp_path):
    gait = save_gait_file(
        tmp_path / "gait.json",
        GaitFile(params=STEPPING, sample_period_s=0.02, target_speed_mps=0.06),
    )
    out = _cli("convergence", gait, "--cycles", 4, "--json", tmp_path / "c.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "trustworthy" in out.stdout
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["trustworthy"] and len(doc["per_speed"][0]["variants"]) == 6
    out = _cli("convergence", gait, "--cycles", 4, "--physics-timestep", 0.01, cwd=tmp_path)
    assert out.returncode == 1 and "NOT trustworthy" in out.stdout
    out = _cli("evaluate", "--gait", gait, "--cycles", 3, "--physics-timestep", 0.001, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    out = _cli("evaluate", "--gait", gait, "--physics-timestep", 1.0, cwd=tmp_path)
    assert out.returncode != 0 and "--physics-timestep" in out.stderr
    assert "Traceback" not in out.stderr


# ---------------------------------------------------------------------------------------
# bench top-speed
# ---------------------------------------------------------------------------------------
def test_top_speed_gates_by_hand():
    good = {"mean_speed_mps": 0.27, "max_tilt_deg": 9.9, "contact_slip_mm": 4.9, "falls": 0}
    assert all(top_speed.gates(0.25, good, True, 5.0).values())  # 8 % over the target
    assert not top_speed.gates(0.25, dict(good, mean_speed_mps=0.224), True, 5.0)["tracked"]
    assert not top_speed.gates(0.25, dict(good, max_tilt_deg=10.5), True, 5.0)["tilt"]
    assert not top_speed.gates(0.25, dict(good, contact_slip_mm=5.1), True, 5.0)["slip"]
    assert not top_speed.gates(0.25, dict(good, falls=1), True, 5.0)["no_falls"]
    assert not top_speed.gates(0.25, good, False, 5.0)["converged"]
    rows = [
        {"target_speed_mps": 0.1, "gates": {"a": True}},
        {"target_speed_mps": 0.2, "gates": {"a": True}},
        {"target_speed_mps": 0.3, "gates": {"a": False}},
    ]
    assert top_speed.top_speed(rows) == 0.2
    assert top_speed.top_speed(rows[2:]) is None


def test_bench_top_speed_command(tmp_path):
    gait = save_gait_file(
        tmp_path / "gait.json",
        GaitFile(params=STEPPING, sample_period_s=0.02, per_speed=((0.06, STEPPING),)),
    )
    out = _cli(
        "bench", "top-speed", gait, "--episodes", 1, "--cycles", 4, "--json", tmp_path / "t.json",
        cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "t.json").read_text())
    row = doc["rows"][0]
    metrics = row["metrics"]
    measured = metrics["mean_speed_mps"]
    # The spec's thresholds (README, bench top-speed): tracked within 10 %, tilt <= 10 deg,
    # foot slip <= 5 mm per stance (none measured: no slip), no fall, convergence passed.
    expected = {
        "tracked": abs(measured - 0.06) <= 0.10 * 0.06,
        "tilt": metrics["max_tilt_deg"] <= 10.0,
        "slip": (metrics["contact_slip_mm"] or 0.0) <= 5.0,
        "no_falls": metrics["falls"] == 0,
        "converged": row["convergence"]["trustworthy"] is True,
    }
    assert row["gates"] == expected
    assert doc["top_speed_mps"] == (0.06 if all(expected.values()) else None)
    assert f"{measured:.3f} m/s randomised" in out.stdout


def test_shipped_fast_table_is_a_valid_trot_table():
    gait = load_gait_file(REPO / "configs" / "gaits" / "fast.json")
    assert gait.speeds == [0.05, 0.10, 0.15, 0.20, 0.25, 0.30]
    assert gait.sample_period_s == 0.02
    for _, params in gait.per_speed:
        assert params.phase_order == "trot" and params.period_s >= 8 * 0.02
