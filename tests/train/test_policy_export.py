"""export --policy: the numpy actor equals SB3's own predict, on a trained run and on wide nets.

The oracle is SB3 itself: ``VecNormalize.normalize_obs`` (loaded from the run's pickle) and
``model.predict(deterministic=True)``, plus the same torch policy cast to float64.

Tolerances. SB3 runs the network in float32: every dot product of n terms is rounded
about n times at u = 2**-24 ≈ 6e-8 relative, so torch's action differs from the exact value
of its own float32 weights by roughly √n·u·Σ|w·h|, growing with the size of the action
means. The numpy actor evaluates those same weights in float64, so its difference from
float32 torch is torch's own rounding: measured 8e-9 on this tiny 16x16 run, 3e-7 on a
quickstart 64x64 run (means up to ±1.5), under the 1e-6 of the requirement. Against the
float64 cast of the torch policy (the same arithmetic up to float64 rounding) the
difference is below 1e-12 at any size. On unnormalised observations (thousands) float32
torch's own rounding exceeds 1e-6 (3.7e-6 measured), so there the bound is its worst case
computed from the inputs (:func:`_float32_error_bound`).
"""

from __future__ import annotations

import copy
import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from dogzilla_gait.envs.gait_spaces import ACTION_RANGES, OBS_FIELDS
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.policies.actor import load_policy
from dogzilla_gait.policies.gait_file import model_hash
from dogzilla_gait.train.policy import ObsNormalizer, load_run
from dogzilla_gait.train.policy_export import actor_from_model
from tests.train.conftest import cli

TOLERANCE_VS_FLOAT32 = 1e-6
TOLERANCE_VS_FLOAT64 = 1e-12


@pytest.fixture(scope="module")
def exported(trained_run, tmp_path_factory):
    """The tiny run's policy written by the CLI, and the CLI's output."""
    path = tmp_path_factory.mktemp("policy") / "policy.npz"
    proc = cli("export", str(trained_run), "--policy", str(path))
    return path, proc


@pytest.fixture(scope="module")
def recorded(trained_run):
    """>= 1000 observations from rollouts of the trained policy (sampled actions) in its env."""
    run = load_run(trained_run)
    env = run.make_env()
    try:
        obs, _ = env.reset(seed=11)
        rows = [obs]
        while len(rows) < 1000:
            action = run.predict(obs, deterministic=False)
            obs, _, terminated, truncated, _ = env.step(action)
            rows.append(obs)
            if terminated or truncated:
                obs, _ = env.reset()
                rows.append(obs)
    finally:
        env.close()
    return np.array(rows, dtype=np.float32)


def _sb3_predict(run_dir, obs: np.ndarray, which: str = "best") -> np.ndarray:
    """SB3's own deterministic action for raw observations: VecNormalize, then predict."""
    run = load_run(run_dir, which=which)
    stats = "best_vecnormalize.pkl" if which == "best" else "vecnormalize.pkl"
    venv = VecNormalize.load(str(run_dir / stats), DummyVecEnv([run.make_env]))
    try:
        action, _ = run.model.predict(venv.normalize_obs(obs), deterministic=True)
    finally:
        venv.close()
    return action


def _float64_predict(policy: ActorCriticPolicy, normalized: np.ndarray) -> np.ndarray:
    """The same torch policy in float64, on the float32 normalised observation.

    The layers are called directly: SB3's ``predict`` casts every observation to float32.
    """
    double = copy.deepcopy(policy).double()
    with torch.no_grad():
        x = torch.as_tensor(normalized, dtype=torch.float64)
        mean = double.action_net(double.mlp_extractor.forward_actor(x)).numpy()
    return np.clip(mean, policy.action_space.low, policy.action_space.high)


def _random_observations(n_obs: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    inside = rng.uniform(-10.0, 10.0, size=(3000, n_obs))  # the env's observation box
    wild = rng.normal(0.0, 1e3, size=(500, n_obs))  # far out: VecNormalize's clip_obs acts
    return np.concatenate([inside, wild]).astype(np.float32)


def _float32_error_bound(policy: ActorCriticPolicy, obs: np.ndarray) -> np.ndarray:
    """Worst-case |float32 torch - exact| of a tanh policy's action mean, per entry.

    A float32 dot product of n terms plus a bias errs by at most γ·(Σ|w·h| + |b|),
    γ = (n+1)·u / (1 - (n+1)·u), u = 2**-24, whatever the summation order (Higham,
    *Accuracy and Stability of Numerical Algorithms*, §3.1); an input error e carries
    through |W| and through tanh at its steepest slope within ±e of the exact value, and
    tanh itself is taken as rounded within 2 ulps. The observations are float32 already
    (exact); clipping to the action box only shrinks a difference.
    """
    assert all(
        isinstance(m, (torch.nn.Linear, torch.nn.Tanh)) for m in policy.mlp_extractor.policy_net
    )
    u = float(np.finfo(np.float32).eps) / 2
    layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(policy.action_net)
    h = np.asarray(obs, dtype=np.float64)
    err = np.zeros_like(h)
    for index, layer in enumerate(layers):
        w = layer.weight.detach().double().numpy()
        b = layer.bias.detach().double().numpy()
        n = w.shape[1] + 1
        gamma = n * u / (1.0 - n * u)
        pre = h @ w.T + b
        err = err @ np.abs(w).T + gamma * ((np.abs(h) + err) @ np.abs(w).T + np.abs(b))
        if index < len(layers) - 1:
            h = np.tanh(pre)
            slope = 1.0 - np.tanh(np.maximum(np.abs(pre) - err, 0.0)) ** 2
            err = slope * err + 4.0 * u * np.abs(h)
    return err


def test_exported_file_is_plain_arrays_with_the_run_s_layout(exported, trained_run):
    path, proc = exported
    assert f"wrote {path}" in proc.stdout
    with np.load(path, allow_pickle=False) as npz:
        assert all(npz[name].dtype.kind in "fU" for name in npz.files)
        meta = json.loads(str(npz["metadata"]))
    run = load_run(trained_run)
    assert meta["env_id"] == "DogzillaGait-v1" and meta["acts_every"] == "gait_cycle"
    assert meta["model_hash"] == model_hash() == run.record["model_hash"]
    assert meta["control_period_s"] == run.config.env.control_period_s
    fields = meta["observation"]["fields"]
    assert [f["name"] for f in fields[:8]] == [f.name for f in OBS_FIELDS]
    assert [f["name"] for f in fields if f["privileged"]] == ["speed_mps", "margin_mean_clipped_m"]
    actions = meta["action"]["fields"]
    assert [f["name"] for f in actions] == list(run.config.env.action_fields)
    assert all([f["low"], f["high"]] == list(ACTION_RANGES[f["name"]]) for f in actions)
    assert meta["network"] == {"hidden_layers": 2, "activation": "tanh"}  # net_arch [16, 16]
    assert meta["normalization"]["clip_obs"] == 10.0
    assert meta["source"]["model"] == "best"


def test_observation_layout_is_what_the_env_returns(trained_run):
    """Entry 0 is V_ref / its scale; the previous action is the last entries."""
    env = load_run(trained_run).make_env(target_speed_range_mps=None, target_speed_mps=0.12)
    try:
        names = [f.name for f in env.observation_fields]
        obs, _ = env.reset(seed=0)
        assert obs.shape == (len(names),)
        assert obs[0] * env.observation_fields[0].scale == pytest.approx(0.12, abs=1e-6)
        action = np.array([0.5, -0.25, 0.75, -1.0], dtype=np.float32)
        obs, *_ = env.step(action)
        prev = [names.index(f"prev_action_{f}") for f in env.action_fields]
        np.testing.assert_allclose(obs[prev], action)
    finally:
        env.close()


def test_numpy_actor_equals_sb3_on_recorded_and_random_observations(
    exported, trained_run, recorded
):
    actor = load_policy(exported[0])
    assert len(recorded) >= 1000
    for obs in (recorded, _random_observations(recorded.shape[1], seed=5)):
        expected = _sb3_predict(trained_run, obs)
        got = actor.act(obs)
        assert got.shape == expected.shape
        assert np.max(np.abs(got - expected)) <= TOLERANCE_VS_FLOAT32
        # One observation at a time (the robot's call) gives the same rows.
        np.testing.assert_allclose(
            [actor.act(o) for o in obs[:50]], expected[:50], atol=TOLERANCE_VS_FLOAT32
        )
        # The float64 twin of the torch policy: the same arithmetic, exactly.
        run = load_run(trained_run)
        exact = _float64_predict(run.model.policy, run.normalize(obs))
        assert np.max(np.abs(actor.act(obs) - exact)) <= TOLERANCE_VS_FLOAT64


def _wide_policy(activation, seed: int, gain: float) -> ActorCriticPolicy:
    """The default 64x64 MlpPolicy, its action layer grown ``gain`` times (as training does)."""
    torch.manual_seed(seed)
    policy = ActorCriticPolicy(
        spaces.Box(-10.0, 10.0, (12,), np.float32),
        spaces.Box(-1.0, 1.0, (4,), np.float32),
        lr_schedule=lambda _: 0.0,
        net_arch=[64, 64],
        activation_fn=activation,
    )
    with torch.no_grad():
        policy.action_net.weight.mul_(gain)  # SB3's orthogonal init has gain 0.01
        policy.action_net.bias.uniform_(-0.5, 0.5)
    return policy


def _layout(n_obs: int, n_act: int) -> dict:
    return {
        "env_id": "DogzillaGait-v1",
        "model_hash": None,
        "control_period_s": 0.02,
        "acts_every": "gait_cycle",
        "observation": {
            "fields": [
                {"name": f"o{i}", "unit": "1", "scale": 1.0, "privileged": False}
                for i in range(n_obs)
            ]
        },
        "action": {
            "map": "linear",
            "fields": [{"name": f"a{i}", "low": -1.0, "high": 1.0} for i in range(n_act)],
        },
    }


@pytest.mark.parametrize(
    "activation", [torch.nn.Tanh, torch.nn.ReLU, torch.nn.ELU, torch.nn.LeakyReLU]
)
def test_numpy_actor_equals_torch_on_default_size_networks(activation, tmp_path):
    """64x64 nets, every activation. At gain 20 the action means reach about ±1, as a
    trained policy's do; at gain 150 they reach ±4-8, half the actions are clipped, and
    float32 torch itself is only good to ~1e-6 (its rounding grows with Σ|w·h|), so there
    only the float64 twin is held to the exact bound and float32 to 1e-5."""
    from dogzilla_gait.policies.actor import save_policy

    rng = np.random.default_rng(3)
    normalizer = ObsNormalizer(
        mean=rng.normal(0.0, 2.0, 12), var=rng.uniform(0.01, 4.0, 12), epsilon=1e-8, clip_obs=5.0
    )
    obs = _random_observations(12, seed=9)
    normalized = normalizer(obs)
    for gain, float32_tolerance in ((20.0, TOLERANCE_VS_FLOAT32), (150.0, 1e-5)):
        policy = _wide_policy(activation, seed=7, gain=gain)
        actor = actor_from_model(SimpleNamespace(policy=policy), normalizer, _layout(12, 4))
        actor = load_policy(save_policy(tmp_path / f"wide{gain}.npz", actor))
        expected, _ = policy.predict(normalized, deterministic=True)
        got = actor.act(obs)
        if gain > 100:
            assert 0.2 < np.mean(np.abs(expected) < 1.0) < 0.9  # the clip acts often
        assert np.max(np.abs(got - expected)) <= float32_tolerance
        assert np.max(np.abs(got - _float64_predict(policy, normalized))) <= TOLERANCE_VS_FLOAT64


def test_a_run_without_normalisation_exports_no_statistics(tmp_path):
    from dogzilla_gait.policies.actor import save_policy

    policy = _wide_policy(torch.nn.Tanh, seed=2, gain=20.0)
    actor = actor_from_model(SimpleNamespace(policy=policy), None, _layout(12, 4))
    path = save_policy(tmp_path / "plain.npz", actor)
    with np.load(path, allow_pickle=False) as npz:
        assert "obs_mean" not in npz.files and "obs_var" not in npz.files
    obs = _random_observations(12, seed=4)  # unnormalised: entries up to ~3900
    expected, _ = policy.predict(obs, deterministic=True)
    # float32 torch's rounding grows with |W||x|: held to its worst-case bound, not 1e-6.
    bound = _float32_error_bound(policy, obs) + TOLERANCE_VS_FLOAT64
    assert np.all(np.abs(load_policy(path).act(obs) - expected) <= bound)


def test_policies_numpy_cannot_compute_are_refused():
    sde = ActorCriticPolicy(
        spaces.Box(-1.0, 1.0, (3,), np.float32),
        spaces.Box(-1.0, 1.0, (2,), np.float32),
        lr_schedule=lambda _: 0.0,
        use_sde=True,
    )
    with pytest.raises(ArtifactError, match="gSDE"):
        actor_from_model(SimpleNamespace(policy=sde), None, _layout(3, 2))
    odd = _wide_policy(torch.nn.Tanh, seed=1, gain=1.0)
    odd.mlp_extractor.policy_net[1] = torch.nn.LeakyReLU(0.2)
    with pytest.raises(ArtifactError, match="activation"):
        actor_from_model(SimpleNamespace(policy=odd), None, _layout(12, 4))
    with pytest.raises(ArtifactError, match="layout lists 3 entries, the policy takes 12"):
        actor_from_model(
            SimpleNamespace(policy=_wide_policy(torch.nn.Tanh, 1, 1.0)), None, _layout(3, 4)
        )


def test_export_cli_writes_both_files_or_refuses_before_work(trained_run, tmp_path):
    policy, gait = tmp_path / "p.npz", tmp_path / "g.json"
    cli("export", str(trained_run), "--policy", str(policy), "--out", str(gait))
    assert load_policy(policy).action_fields == ["xs_mm", "xg_mm", "zm_mm", "beta"]
    assert json.loads(gait.read_text())["kind"] == "dogzilla-gait/gait"

    def refused(*args: str, message: str) -> None:
        proc = cli("export", str(trained_run), *args, check=False)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 2 and message in lines[0] and lines[1].startswith("  fix:")

    refused(message="export needs --out, --policy or both")
    refused("--policy", str(tmp_path / "p.pt"), message="is not an .npz file")
    before = policy.read_bytes()
    refused("--policy", str(policy), message="exists already")
    assert policy.read_bytes() == before
    # A gait file in the way: nothing is written, not even the policy.
    fresh = tmp_path / "fresh.npz"
    refused("--policy", str(fresh), "--out", str(gait), message="exists already")
    assert not fresh.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.json", "p.npz"]


def test_bench_policy_reports_times_and_agreement(exported, tmp_path):
    out = tmp_path / "bench.json"
    proc = cli("bench", "policy", str(exported[0]), "--calls", "300", "--json", str(out))
    assert "numpy actor.act" in proc.stdout and "torch model.predict" in proc.stdout
    result = json.loads(out.read_text())
    assert result["calls"] == 300
    assert result["max_abs_action_diff"] <= TOLERANCE_VS_FLOAT32
    assert result["numpy_median_s"] > 0 and result["torch_median_s"] > 0
    assert result["ratio_torch_over_numpy"] == pytest.approx(
        result["torch_median_s"] / result["numpy_median_s"]
    )
