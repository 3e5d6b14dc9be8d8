"""Rollout workers: each process collects its envs' share of a PPO rollout with its own
copy of the policy, so no env waits for another between steps (``vec_env: workers``).

SB3's ``SubprocVecEnv`` steps every env in lockstep: at each step the main process
computes every action while the workers wait, then every worker waits for the slowest
env (a longer gait cycle, a reset's settling) before the next. Here PPO hands each worker
the policy's weights and the observation statistics once per rollout; the worker runs
``n_steps`` steps of each of its envs, drawing actions from the policy's diagonal Gaussian
in numpy, and returns the whole record. :class:`WorkerPPO` then replays the record step by
step through VecNormalize's statistics and the callbacks, fills SB3's rollout buffer, and
``PPO.train`` learns from it unchanged.

Two things differ from SB3's loop: each env scales its observations by its own copy of
the statistics (the main process's at the rollout's start, then taking that env's
observations step by step; the main process's statistics take every env's, for the next
rollout), and each env draws its actions from its own generator, seeded by the run's
seed, the env's index and the rollout's index. So a run does not depend on how many
workers share its envs. A stop (Ctrl-C, a spent budget) takes effect at the end of the
rollout under way, and the simulated time of the whole rollout is counted. Imported only
where a run trains (it loads torch).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import traceback
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from dogzilla_gait.policies.actor_net import activate

Layer = Tuple[np.ndarray, np.ndarray]  # (weight (out, in), bias), float32
LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)


@dataclasses.dataclass
class ObsStats:
    """VecNormalize's observation statistics (SB3's RunningMeanStd: mean, variance,
    count) and its scaling ``clip((obs - mean) / sqrt(var + epsilon), -clip, clip)``."""

    mean: np.ndarray
    var: np.ndarray
    count: float
    epsilon: float
    clip: float

    def update(self, obs: np.ndarray) -> None:
        """Take one observation, as ``RunningMeanStd.update`` takes a batch of one."""
        delta = np.asarray(obs, dtype=np.float64) - self.mean
        total = self.count + 1.0
        self.mean = self.mean + delta / total
        self.var = (self.var * self.count + delta * delta * self.count / total) / total
        self.count = total

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The scaled observation, as float32 (what the network is fed)."""
        scaled = (np.asarray(obs, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.minimum(np.maximum(scaled, -self.clip), self.clip).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class PolicyCopy:
    """What a worker needs of the policy for one rollout: both nets, the Gaussian's log
    std, the action box and VecNormalize's observation statistics as they stand.

    Attributes:
        actor: the policy net's hidden layers; ``action`` its output layer.
        critic: the value net's hidden layers; ``value`` its output layer.
        activation: one of :data:`~dogzilla_gait.policies.actor_net.ACTIVATIONS`.
        log_std: the Gaussian's log standard deviation, ``(n_act,)``.
        low, high: the action box the env is given the sample clipped into.
        obs_stats: the observation statistics at the rollout's start; None when the
            run does not normalise observations.
    """

    actor: Tuple[Layer, ...]
    action: Layer
    critic: Tuple[Layer, ...]
    value: Layer
    activation: str
    log_std: np.ndarray
    low: np.ndarray
    high: np.ndarray
    obs_stats: Optional[ObsStats] = None

    def _net(self, hidden: Sequence[Layer], out: Layer, x: np.ndarray) -> np.ndarray:
        h = x
        for weight, bias in hidden:
            h = activate(self.activation, h @ weight.T + bias)
        return h @ out[0].T + out[1]

    def value_of(self, obs: np.ndarray) -> float:
        """The value net's estimate for a normalised observation."""
        return float(self._net(self.critic, self.value, obs)[0])

    def sample(self, obs: np.ndarray, rng: np.random.Generator) -> Tuple[np.ndarray, float, float]:
        """An action drawn from the Gaussian at a normalised observation, its log
        probability (SB3's DiagGaussianDistribution) and the value estimate."""
        mean = self._net(self.actor, self.action, obs)
        std = np.exp(self.log_std)
        action = (mean + std * rng.standard_normal(mean.shape)).astype(np.float32)
        z = (action - mean) / std
        log_prob = float(np.sum(-0.5 * z * z - self.log_std - LOG_SQRT_2PI))
        return action, log_prob, self.value_of(obs)


def policy_copy(policy: Any, vecnorm: Any) -> PolicyCopy:
    """A :class:`PolicyCopy` of an SB3 MlpPolicy and its VecNormalize (or None)."""
    from dogzilla_gait.train.policy_export import actor_layers, critic_layers

    actor, activation, action = actor_layers(policy)
    critic, value = critic_layers(policy)
    log_std = policy.log_std.detach().cpu().numpy().astype(np.float32, copy=True)
    space = policy.action_space
    stats = None
    if vecnorm is not None and vecnorm.norm_obs:
        rms = vecnorm.obs_rms
        stats = ObsStats(
            np.array(rms.mean, dtype=np.float64),
            np.array(rms.var, dtype=np.float64),
            float(rms.count),
            float(vecnorm.epsilon),
            float(vecnorm.clip_obs),
        )
    return PolicyCopy(
        tuple(actor),
        action,
        tuple(critic),
        value,
        activation,
        log_std,
        np.asarray(space.low, dtype=np.float32),
        np.asarray(space.high, dtype=np.float32),
        stats,
    )


@dataclasses.dataclass
class EnvRollout:
    """One env's part of a rollout, step by step (``n`` steps).

    Attributes:
        obs: the normalised observation each action was drawn at, ``(n, n_obs)``.
        next_raw: the raw observation each step returned (after a reset, the reset's),
            what VecNormalize's statistics take, ``(n, n_obs)``.
        actions: the drawn (unclipped) actions, ``(n, n_act)``.
        values, log_probs, rewards: ``(n,)``; rewards raw.
        dones: ``(n,)`` bool; ``terminal_values``: the value estimate of the last
            observation where the episode was cut off by its time limit, else 0.
        infos: each step's info dict.
        last_raw: the raw observation the env stands at after the rollout.
    """

    obs: np.ndarray
    next_raw: np.ndarray
    actions: np.ndarray
    values: np.ndarray
    log_probs: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    terminal_values: np.ndarray
    infos: List[Dict[str, Any]]
    last_raw: np.ndarray


def _env_step(env: Any, action: np.ndarray) -> Tuple[np.ndarray, float, bool, Dict[str, Any]]:
    """One step in SB3's VecEnv convention: reset after the episode's end, the last
    observation kept in ``info["terminal_observation"]``."""
    obs, reward, terminated, truncated, info = env.step(action)
    done = bool(terminated or truncated)
    info["TimeLimit.truncated"] = bool(truncated and not terminated)
    if done:
        info["terminal_observation"] = obs
        obs, _ = env.reset()
    return obs, float(reward), done, info


def collect_env(
    env: Any, obs: np.ndarray, policy: PolicyCopy, n_steps: int, seed: Sequence[int]
) -> EnvRollout:
    """``n_steps`` steps of one env from its current raw observation ``obs``.

    The observations are scaled by the env's own copy of the statistics, which takes
    each observation the env returns before scaling it, as VecNormalize does (the main
    process's statistics take every env's): a fresh run's first rollout is then not
    scaled by the statistics of its reset alone.
    """
    rng = np.random.default_rng(list(seed))
    stats = None if policy.obs_stats is None else dataclasses.replace(policy.obs_stats)

    def scaled(raw: np.ndarray) -> np.ndarray:
        return np.asarray(raw, dtype=np.float32) if stats is None else stats.normalize(raw)

    n_obs, n_act = len(obs), len(policy.log_std)
    out = EnvRollout(
        np.empty((n_steps, n_obs), np.float32),
        np.empty((n_steps, n_obs), np.float32),
        np.empty((n_steps, n_act), np.float32),
        np.empty(n_steps),
        np.empty(n_steps),
        np.empty(n_steps),
        np.zeros(n_steps, bool),
        np.zeros(n_steps),
        [],
        obs,
    )
    x = scaled(obs)
    for t in range(n_steps):
        action, out.log_probs[t], out.values[t] = policy.sample(x, rng)
        clipped = np.minimum(np.maximum(action, policy.low), policy.high)
        out.obs[t], out.actions[t] = x, action
        obs, out.rewards[t], done, info = _env_step(env, clipped)
        out.next_raw[t], out.dones[t] = obs, done
        if stats is not None:
            stats.update(obs)
        x = scaled(obs)
        if done and info["TimeLimit.truncated"]:
            out.terminal_values[t] = policy.value_of(scaled(info["terminal_observation"]))
        info.pop("terminal_observation", None)
        out.infos.append(info)
    out.last_raw = np.asarray(obs, dtype=np.float32)
    return out


class _Envs:
    """A worker's envs and their current raw observations; ``do_<command>`` answers
    the main process's commands."""

    def __init__(self, factories: Sequence[Callable[[], Any]]) -> None:
        self.envs = [factory() for factory in factories]
        self.obs: List[Any] = [None] * len(self.envs)

    def do_reset(self, jobs: Sequence[Tuple[Optional[int], Dict[str, Any]]]) -> List[Any]:
        answer = []
        for j, (seed, options) in enumerate(jobs):
            self.obs[j], info = self.envs[j].reset(
                seed=seed, **({"options": options} if options else {})
            )
            answer.append((self.obs[j], info))
        return answer

    def do_step(self, actions: Sequence[np.ndarray]) -> List[Any]:
        answer = []
        for j, action in enumerate(actions):
            self.obs[j], reward, done, info = _env_step(self.envs[j], action)
            answer.append((self.obs[j], reward, done, info))
        return answer

    def do_collect(self, job: Tuple[PolicyCopy, int, Sequence[Sequence[int]]]) -> List[EnvRollout]:
        policy, n_steps, seeds = job
        answer = []
        for j, env in enumerate(self.envs):
            answer.append(collect_env(env, self.obs[j], policy, n_steps, seeds[j]))
            self.obs[j] = answer[-1].last_raw
        return answer

    def do_get_attr(self, job: Tuple[str, List[int]]) -> List[Any]:
        return [self.envs[j].get_wrapper_attr(job[0]) for j in job[1]]

    def do_set_attr(self, job: Tuple[str, Any, List[int]]) -> List[None]:
        for j in job[2]:
            setattr(self.envs[j], job[0], job[1])
        return [None] * len(job[2])

    def do_env_method(self, job: Tuple[str, Any, Any, List[int]]) -> List[Any]:
        name, args, kwargs, local = job
        return [self.envs[j].get_wrapper_attr(name)(*args, **kwargs) for j in local]

    def do_is_wrapped(self, job: Tuple[Any, List[int]]) -> List[bool]:
        return [is_wrapped(self.envs[j], job[0]) for j in job[1]]

    def do_spaces(self, _: Any) -> Tuple[Any, Any]:
        return self.envs[0].observation_space, self.envs[0].action_space

    def do_close(self, _: Any) -> None:
        for env in self.envs:
            env.close()


def _serve(remote: Any, factories: Sequence[Callable[[], Any]]) -> None:
    """A worker's loop: build its envs, answer the main process until ``close``. An error
    goes back to the main process with its trace; an env that cannot be built makes every
    answer that error."""
    try:
        envs, failed = _Envs(factories), None
    except Exception as exc:
        envs, failed = None, (exc, traceback.format_exc())
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        try:
            if failed is not None:
                remote.send(("error", failed))
            else:
                remote.send(("ok", getattr(envs, f"do_{cmd}")(data)))
        except Exception as exc:
            remote.send(("error", (exc, traceback.format_exc())))
        if cmd == "close":
            break


def _worker_main(remote: Any, parent_remote: Any, factories: Sequence[Callable[[], Any]]) -> None:
    parent_remote.close()
    _serve(remote, factories)


def worker_count(n_envs: int) -> int:
    """One worker per usable core, at most one per env."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(n_envs, cores or 1))


class RolloutWorkers(VecEnv):
    """``n_envs`` envs in :func:`worker_count` processes (contiguous shares, forkserver),
    a VecEnv to SB3 that :class:`WorkerPPO` asks for whole rollouts (:meth:`collect`)."""

    def __init__(
        self, factories: Sequence[Callable[[], Any]], n_workers: Optional[int] = None
    ) -> None:
        n_envs = len(factories)
        n_workers = worker_count(n_envs) if n_workers is None else max(1, min(n_workers, n_envs))
        bounds = np.linspace(0, n_envs, n_workers + 1).round().astype(int)
        self.shares = [list(range(bounds[w], bounds[w + 1])) for w in range(n_workers)]
        self.where = [(w, j) for w, share in enumerate(self.shares) for j in range(len(share))]
        context = multiprocessing.get_context("forkserver")
        self.remotes, self.processes = [], []
        self.closed = False
        for share in self.shares:
            remote, work_remote = context.Pipe()
            process = context.Process(
                target=_worker_main,
                args=(work_remote, remote, [factories[i] for i in share]),
                daemon=True,  # a crashed main process leaves no worker behind
            )
            process.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        try:
            observation_space, action_space = self._ask(0, "spaces", None)
        except BaseException:
            self.close()  # an env that cannot be built: no worker is left behind
            raise
        super().__init__(n_envs, observation_space, action_space)

    # --- talking to the workers --------------------------------------------------------
    def _ask(self, worker: int, cmd: str, data: Any) -> Any:
        self.remotes[worker].send((cmd, data))
        return self._answer(worker)

    def _answer(self, worker: int) -> Any:
        status, answer = self.remotes[worker].recv()
        if status == "error":
            exc, trace = answer
            raise RuntimeError(f"rollout worker {worker} failed:\n{trace}") from exc
        return answer

    def _broadcast(self, cmd: str, per_worker: Sequence[Any]) -> List[Any]:
        """Send each worker its part, then gather the answers (the workers run meanwhile)."""
        for worker, data in enumerate(per_worker):
            self.remotes[worker].send((cmd, data))
        return [self._answer(worker) for worker in range(len(self.remotes))]

    def _by_worker(self, indices: Any) -> Dict[int, List[int]]:
        local: Dict[int, List[int]] = {}
        for i in self._get_indices(indices):
            worker, j = self.where[i]
            local.setdefault(worker, []).append(j)
        return local

    def _per_env(self, values: Sequence[Any]) -> List[List[Any]]:
        return [[values[i] for i in share] for share in self.shares]

    # --- VecEnv ------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        jobs = self._per_env(list(zip(self._seeds, self._options)))
        results = [r for answer in self._broadcast("reset", jobs) for r in answer]
        self.reset_infos = [info for _, info in results]
        self._reset_seeds()
        self._reset_options()
        return np.stack([obs for obs, _ in results])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray, List[Dict[str, Any]]]:
        results = [
            r for answer in self._broadcast("step", self._per_env(self._actions)) for r in answer
        ]
        obs, rewards, dones, infos = zip(*results)
        return np.stack(obs), np.array(rewards), np.array(dones), list(infos)

    def collect(
        self, policy: PolicyCopy, n_steps: int, seeds: Sequence[Sequence[int]]
    ) -> List[EnvRollout]:
        """Every env's next ``n_steps`` steps with ``policy``, env ``i`` drawing from
        ``seeds[i]``; in env order."""
        jobs = [(policy, n_steps, seeds_) for seeds_ in self._per_env(seeds)]
        return [r for answer in self._broadcast("collect", jobs) for r in answer]

    def close(self) -> None:
        if self.closed:
            return
        for worker in range(len(self.remotes)):
            try:
                self._ask(worker, "close", None)
            except (EOFError, OSError, RuntimeError):
                pass  # the worker is gone already
        for process, remote in zip(self.processes, self.remotes):
            process.join(timeout=10)
            remote.close()
        self.closed = True

    def _gather(self, cmd: str, indices: Any, make: Callable[[List[int]], Any]) -> List[Any]:
        out: List[Any] = []
        for worker, local in self._by_worker(indices).items():
            out.extend(self._ask(worker, cmd, make(local)))
        return out

    def get_attr(self, attr_name: str, indices: Any = None) -> List[Any]:
        return self._gather("get_attr", indices, lambda local: (attr_name, local))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        self._gather("set_attr", indices, lambda local: (attr_name, value, local))

    def env_method(
        self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any
    ) -> List[Any]:
        return self._gather("env_method", indices, lambda local: (method_name, args, kwargs, local))

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> List[bool]:
        return self._gather("is_wrapped", indices, lambda local: (wrapper_class, local))


class WorkerPPO(PPO):
    """SB3's PPO that collects from :class:`RolloutWorkers` whole rollouts at a time (any
    other VecEnv: SB3's own loop). Its saved model is an ordinary PPO zip."""

    def collect_rollouts(
        self, env: Any, callback: Any, rollout_buffer: Any, n_rollout_steps: int
    ) -> bool:
        workers, vecnorm = _unwrap(env)
        if workers is None:
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()
        index = int(self.num_timesteps) // (n_rollout_steps * env.num_envs)
        seeds = [(int(self.seed or 0), i, index) for i in range(env.num_envs)]
        parts = workers.collect(policy_copy(self.policy, vecnorm), n_rollout_steps, seeds)
        go_on = self._replay(parts, vecnorm, callback, rollout_buffer, n_rollout_steps)
        last_raw = np.stack([p.last_raw for p in parts])
        self._last_obs = (
            last_raw if vecnorm is None else vecnorm.normalize_obs(last_raw).astype(np.float32)
        )
        if not go_on:
            return False
        with th.no_grad():
            values = self.policy.predict_values(obs_as_tensor(self._last_obs, self.device))
        rollout_buffer.compute_returns_and_advantage(
            last_values=values, dones=self._last_episode_starts
        )
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _replay(
        self, parts: List[EnvRollout], vecnorm: Any, callback: Any, buffer: Any, n_steps: int
    ) -> bool:
        """The rollout step by step, as SB3's loop would have seen it: statistics,
        callbacks, the info buffer and the rollout buffer. False: a callback asked to stop
        (every step is still counted)."""
        go_on = True
        for t in range(n_steps):
            infos = [p.infos[t] for p in parts]
            dones = np.array([p.dones[t] for p in parts])
            rewards = np.array([p.rewards[t] for p in parts])
            if vecnorm is not None:
                rewards = _normalize_step(
                    vecnorm, np.stack([p.next_raw[t] for p in parts]), rewards, dones
                )
            rewards = rewards + self.gamma * np.array([p.terminal_values[t] for p in parts])
            self.num_timesteps += len(parts)
            callback.update_locals(
                {"infos": infos, "dones": dones, "rewards": rewards, "n_steps": t}
            )
            go_on = callback.on_step() and go_on
            self._update_info_buffer(infos, dones)
            if go_on:
                buffer.add(
                    np.stack([p.obs[t] for p in parts]),
                    np.stack([p.actions[t] for p in parts]),
                    rewards,
                    self._last_episode_starts,
                    th.as_tensor(np.array([p.values[t] for p in parts], dtype=np.float32)),
                    th.as_tensor(np.array([p.log_probs[t] for p in parts], dtype=np.float32)),
                )
            self._last_episode_starts = dones
        return go_on


def _unwrap(env: Any) -> Tuple[Optional[RolloutWorkers], Any]:
    """The RolloutWorkers under ``env`` (None if it has none) and its VecNormalize (or None)."""
    vecnorm = None
    while not isinstance(env, RolloutWorkers):
        if isinstance(env, VecNormalize):
            vecnorm = env
        if not hasattr(env, "venv"):
            return None, None
        env = env.venv
    return env, vecnorm


def _normalize_step(
    vecnorm: Any, next_raw: np.ndarray, rewards: np.ndarray, dones: np.ndarray
) -> np.ndarray:
    """What ``VecNormalize.step_wait`` does to one step's statistics and rewards."""
    if vecnorm.training and vecnorm.norm_obs:
        vecnorm.obs_rms.update(next_raw)
    if vecnorm.training:
        vecnorm._update_reward(rewards)
    normalized = vecnorm.normalize_reward(rewards)
    vecnorm.returns[dones] = 0
    return np.asarray(normalized, dtype=np.float32)
