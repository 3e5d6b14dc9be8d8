"""Rollout workers (``vec_env: workers``): the numpy copy of the policy draws what SB3's
torch policy would, the record fills SB3's buffer as its own loop does, and a run does
not depend on how many workers share its envs."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import VecNormalize

from dogzilla_gait.train.rollout_workers import RolloutWorkers, WorkerPPO, policy_copy
from dogzilla_gait.train.vec_env import EnvFactory

ENV = {"target_speed_range_mps": [0.05, 0.15], "max_cycles": 3}
N_ENVS, N_STEPS = 3, 8


def _model(n_workers: int, seed: int = 5) -> WorkerPPO:
    factories = [EnvFactory(ENV, True) for _ in range(N_ENVS)]
    venv = VecNormalize(RolloutWorkers(factories, n_workers=n_workers), gamma=0.9)
    return WorkerPPO(
        "MlpPolicy",
        venv,
        n_steps=N_STEPS,
        batch_size=12,
        n_epochs=1,
        gamma=0.9,
        policy_kwargs={"net_arch": [16, 16]},
        seed=seed,
        device="cpu",
    )


@pytest.fixture(scope="module")
def collected():
    """One rollout of N_ENVS envs in 1 worker and in 2 workers (the same seed)."""
    out = {}
    for n_workers in (1, 2):
        model = _model(n_workers)
        try:
            model.learn(total_timesteps=N_ENVS * N_STEPS)  # one rollout, one update
            buffer = model.rollout_buffer
            out[n_workers] = {
                "obs": buffer.observations.copy(),
                "actions": buffer.actions.copy(),
                "log_probs": buffer.log_probs.copy(),
                "rewards": buffer.rewards.copy(),
                "starts": buffer.episode_starts.copy(),
                "timesteps": model.num_timesteps,
                "count": model.get_env().obs_rms.count,
            }
        finally:
            model.get_env().close()
    return out


def test_the_numpy_copy_draws_from_the_torch_policys_gaussian():
    model = _model(1)
    try:
        venv = model.get_env()
        venv.obs_rms.mean[:] = 0.3
        venv.obs_rms.var[:] = 2.0
        copy = policy_copy(model.policy, venv)
        rng = np.random.default_rng(0)
        raw = rng.normal(size=(20, venv.observation_space.shape[0])).astype(np.float32)
        obs = np.stack([copy.obs_stats.normalize(r) for r in raw])
        # the scaling is VecNormalize's own
        np.testing.assert_allclose(obs, venv.normalize_obs(raw), atol=1e-6)
        draws = [copy.sample(x, rng) for x in obs]
        actions = np.stack([a for a, _, _ in draws])
        with th.no_grad():
            values, log_prob, _ = model.policy.evaluate_actions(
                th.as_tensor(obs), th.as_tensor(actions)
            )
        np.testing.assert_allclose([lp for _, lp, _ in draws], log_prob.numpy(), atol=1e-4)
        np.testing.assert_allclose([v for _, _, v in draws], values.numpy().ravel(), atol=1e-5)
    finally:
        model.get_env().close()


def test_a_rollout_does_not_depend_on_the_number_of_workers(collected):
    one, two = collected[1], collected[2]
    for key in ("obs", "actions", "log_probs", "rewards", "starts"):
        np.testing.assert_array_equal(one[key], two[key], err_msg=key)
    assert one["timesteps"] == two["timesteps"] == N_ENVS * N_STEPS


def test_the_buffer_holds_what_the_policy_did(collected):
    run = collected[2]
    # every env ran max_cycles = 3 steps per episode: a start every third step after the first
    starts = run["starts"]
    assert starts[0].all()
    assert (starts[1:3] == 0).all() and starts[3].all() and starts[6].all()
    # the statistics took the reset and every step, as VecNormalize's own loop
    assert run["count"] == pytest.approx(1e-4 + N_ENVS + N_ENVS * N_STEPS)
    assert np.isfinite(run["log_probs"]).all() and np.abs(run["rewards"]).max() > 0


def test_a_worker_error_reaches_the_main_process():
    workers = RolloutWorkers([EnvFactory(ENV, True)], n_workers=1)
    try:
        with pytest.raises(RuntimeError, match="rollout worker 0 failed"):
            workers.env_method("no_such_method")
        assert workers.get_attr("dt")[0] > 0  # the worker serves on
    finally:
        workers.close()


def test_an_env_that_cannot_be_built_is_reported_and_leaves_no_worker():
    with pytest.raises(RuntimeError, match="no_such_keyword"):
        RolloutWorkers([EnvFactory({"no_such_keyword": 1}, True)], n_workers=1)
    import multiprocessing

    assert not [p for p in multiprocessing.active_children() if p.is_alive()]


def test_each_env_scales_its_observations_as_vecnormalize_would_on_its_own():
    # The oracle is SB3's own RunningMeanStd, fed the env's reset and every observation
    # its steps return, in order; each action was drawn at the scaling of the moment.
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    model = _model(1)
    try:
        venv = model.get_env()
        workers = venv.venv
        raw0 = workers.reset()
        venv.obs_rms = RunningMeanStd(shape=raw0.shape[1:])
        venv.obs_rms.update(raw0[:1])
        oracle = RunningMeanStd(shape=raw0.shape[1:])
        oracle.update(raw0[:1])
        part = workers.collect(policy_copy(model.policy, venv), 7, [(0, i, 0) for i in range(3)])[0]
        seen = raw0[0]
        for t in range(7):
            expected = np.clip((seen - oracle.mean) / np.sqrt(oracle.var + venv.epsilon), -10, 10)
            np.testing.assert_allclose(part.obs[t], expected, atol=1e-5, err_msg=str(t))
            seen = part.next_raw[t]
            oracle.update(seen[None])
    finally:
        model.get_env().close()
