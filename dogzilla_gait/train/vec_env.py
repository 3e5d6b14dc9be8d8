"""The envs PPO trains in: picklable factories, the simulated-time clock, vectorisation.

Every training env is wrapped in :class:`SimClock`, so budgets count simulated seconds
(settling after resets included); ``SubprocVecEnv`` workers ignore Ctrl-C so that the main
process alone decides to stop, save and close them.
"""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass
from typing import Any, Dict

import gymnasium as gym

from dogzilla_gait.envs import ENV_ID
from dogzilla_gait.train.config import TrainConfig
from dogzilla_gait.train.config_base import env_class


class SimClock(gym.Wrapper):
    """Counts the simulated seconds an env consumes (settling and cycles).

    Each step's ``info["sim_s"]`` carries the seconds of that cycle plus those of any
    reset since the previous step, so summing it over steps counts everything.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._pending = 0.0

    def _consumed(self) -> float:
        base = self.env.unwrapped
        rollout = base.last_rollout
        return 0.0 if rollout is None else len(rollout["ctrl"]) * base.dt

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._pending += self._consumed()
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["sim_s"] = self._pending + self._consumed()
        self._pending = 0.0
        return obs, reward, terminated, truncated, info


@dataclass(frozen=True)
class EnvFactory:
    """Builds one training env (picklable, so SubprocVecEnv workers can call it)."""

    env_kwargs: Dict[str, Any]
    ignore_sigint: bool = False
    env_id: str = ENV_ID

    def __call__(self) -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        if self.ignore_sigint:
            # Ctrl-C reaches the whole process group; the main process alone decides to
            # stop, save and close the workers.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        return Monitor(SimClock(env_class(self.env_id)(**self.env_kwargs)))


def pin_threads(n: int) -> None:
    """One fixed torch thread count (float reductions, hence results, depend on it)."""
    import torch

    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)  # inherited by env workers
    torch.set_num_threads(n)
    try:
        torch.set_num_interop_threads(n)
    except RuntimeError:  # already set in this process (a second run in one interpreter)
        pass


def make_vec_env(config: TrainConfig) -> Any:
    """The training envs: ``n_envs`` of them, vectorised as configured (``workers``: each
    process collects whole rollouts itself, :mod:`~dogzilla_gait.train.rollout_workers`)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    ppo = config.ppo
    kwargs = config.env_kwargs()
    env_id = config.env_id
    if ppo.vec_env == "workers":
        from dogzilla_gait.train.rollout_workers import RolloutWorkers

        return RolloutWorkers([EnvFactory(kwargs, True, env_id) for _ in range(ppo.n_envs)])
    if ppo.vec_env == "subproc":
        fns = [EnvFactory(kwargs, True, env_id) for _ in range(ppo.n_envs)]
        return SubprocVecEnv(fns, start_method="forkserver")
    return DummyVecEnv([EnvFactory(kwargs, False, env_id) for _ in range(ppo.n_envs)])


def eval_env(config: TrainConfig) -> Any:
    """The held-out evaluation env: the training env at one fixed speed per episode
    (``eval.cycles`` gait cycles long; a residual env keeps its own episode length)."""
    if config.env_id != ENV_ID:
        return config.make_env(target_speed_range_mps=None)
    return config.make_env(target_speed_range_mps=None, max_cycles=config.eval.cycles)
