"""``dogzilla-gait bench train-throughput``: physics steps/s inside PPO over bare ``mj_step``.

Two envs are measured, each by its training config: the per-cycle env (``--config``,
DogzillaGait-v1 of the quickstart) and the command policy's env (``--command-config``,
DogzillaCommand-v0, one action per half cycle). For each, both sides use the two cores
the same way and do the same physics. The bare side is two worker processes side by
side, each replaying, from ``home``, the joint targets the config's env applied over
BARE_EPISODES episodes of its own worlds (settling included, the initial policy's mean
action: zero), world after world (``data.ctrl[:] = row; mj_step``, nothing else), in
whole passes over the worlds; its throughput is their summed rates. The worlds are
those the env trains in, drawn by the env itself: a config whose worlds mix rough and
plane floors gets the same mix on the bare side (BARE_EPISODES times the config's
``rough_probability`` of them rough, the others not), since a height field makes the
physics itself slower. The PPO side is a real training run of the config (its
vectorised envs, its learner updates), timed over ``learn``, its physics steps counted
from the simulated time the envs report (settling included). The bare side is measured
before and after the PPO side, and an env's ratio is PPO's rate over their mean, so a
drift of the machine's speed during the run shows as the two bare numbers differing.

The JSON's ``results`` keep the per-cycle env's numbers at the top level (``ratio`` is
its ratio) and carry every env's under
``envs``, keyed by env id; ``passed`` counts the envs whose ratio meets GOAL_RATIO.
Each env also carries the load average around its measurement and its physics steps per
CPU second over the bare loop's (``cpu_ratio``, PPO's learner and env workers together,
read from ``/proc``; None elsewhere): other jobs on the cores move the wall-clock ratio
far more than this one.
"""

from __future__ import annotations

import multiprocessing
import os
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.errors import ParameterError

DEFAULT_CONFIG = "configs/quickstart.yaml"
DEFAULT_COMMAND_CONFIG = "configs/commands.yaml"
BARE_WORKERS = 2
# Episodes of the env's own worlds the bare side replays (a multiple of 2: half rough
# when the config's rough_probability is 0.5).
BARE_EPISODES = 8
# The goal: PPO keeps at least this share of the bare physics rate of the same cores.
GOAL_RATIO = 0.8

# One world the bare side replays: its model, the full physics state at ``home``, the
# joint targets of every physics step (n, nu).
BareWorld = Tuple[Any, np.ndarray, np.ndarray]


def _bare_worker(job: Tuple[List[BareWorld], float]) -> Tuple[int, float, float, float]:
    """Replay every world from its start state, in whole passes, for at least ``seconds``:
    steps done, start and end time, CPU seconds."""
    import mujoco

    worlds, seconds = job
    datas = [mujoco.MjData(model) for model, _, _ in worlds]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    steps = 0
    cpu = time.process_time()
    start = time.perf_counter()
    deadline = start + seconds
    while time.perf_counter() < deadline:
        for (model, state, ctrl), data in zip(worlds, datas):
            mujoco.mj_setState(model, data, state, spec)
            mujoco.mj_forward(model, data)
            for row in ctrl:
                data.ctrl[:] = row
                mujoco.mj_step(model, data)
            steps += len(ctrl)
    return steps, start, time.perf_counter(), time.process_time() - cpu


def bare_rate(worlds: List[BareWorld], seconds: float) -> Tuple[float, float]:
    """Physics steps/s of BARE_WORKERS processes replaying ``worlds`` side by side, and
    their steps per CPU second."""
    context = multiprocessing.get_context("spawn")
    jobs = [(worlds, seconds)] * BARE_WORKERS
    with context.Pool(BARE_WORKERS) as pool:
        results = pool.map(_bare_worker, jobs)
    # each worker's own rate over its own window; side by side, they add up
    rate = sum(steps / (end - begin) for steps, begin, end, _ in results)
    cpu_s = sum(cpu for *_, cpu in results)
    return float(rate), float(sum(r[0] for r in results) / cpu_s)


def _cpu_s(pid: int) -> Optional[float]:
    """CPU seconds (user + system) a live process has used; None where /proc is absent."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _worker_pids(venv: Any) -> List[int]:
    """The env worker processes under a (wrapped) vec env; none for in-process envs."""
    while not hasattr(venv, "processes") and hasattr(venv, "venv"):
        venv = venv.venv
    return [p.pid for p in getattr(venv, "processes", [])]


def _workers_cpu_s(pids: Sequence[int]) -> Optional[float]:
    times = [_cpu_s(pid) for pid in pids]
    return None if None in times else float(sum(times))  # type: ignore[arg-type]


def _is_rough(env: Any) -> bool:
    """Whether the env's current world has a rough floor (bumps, not a flat height field)."""
    bump_mm = getattr(env.world, "rough_bump_mm", None)
    return bool(bump_mm)


def _rough_probability(env: Any) -> float:
    """The share of the env's worlds with a rough floor (0 without rough floors)."""
    ranges = getattr(env, "disturbances", None)
    if ranges is None or not getattr(ranges, "rough_floor", False):
        return 0.0
    return float(ranges.rough_probability)


def _episode(env: Any, seed: int) -> BareWorld:
    """One episode of zero actions: the world's model, its ``home`` state and every
    physics step's joint targets (settling included, after latency: what was applied)."""
    import mujoco

    env.reset(seed=seed)
    rows = [np.asarray(env.last_rollout["ctrl"], dtype=float)]
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(action)
        rows.append(np.asarray(env.last_rollout["ctrl"], dtype=float))
        done = terminated or truncated
    model = env.model
    data = mujoco.MjData(model)
    env.sim.reset_home(model, data)
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return model, state, np.concatenate(rows)


def recorded_worlds(config: Any, episodes: int = BARE_EPISODES) -> Tuple[List[BareWorld], int]:
    """``episodes`` of the config's env in its own worlds, as many rough as its
    ``rough_probability`` asks (rounded); the worlds and how many are rough."""
    env = config.make_env()
    try:
        n_rough = int(round(_rough_probability(env) * episodes))
        want = {True: n_rough, False: episodes - n_rough}
        worlds: List[BareWorld] = []
        seed = 0
        while len(worlds) < episodes:
            if seed > 100 * episodes:
                raise ParameterError(
                    f"{config.env_id}: no {episodes} worlds with {n_rough} rough ones drawn",
                    "check the config's disturbances (rough_probability)",
                )
            world = _episode(env, seed)
            rough = _is_rough(env)
            if want[rough] > 0:
                want[rough] -= 1
                worlds.append(world)
            seed += 1
        return worlds, n_rough
    finally:
        env.close()


def ppo_rate(config: Any) -> Dict[str, float]:
    """Physics steps/s over ``learn`` of a training run of ``config`` (in a scratch folder)."""
    from dogzilla_gait.train.ppo import Trainer
    from dogzilla_gait.train.stop import StopFlag

    with tempfile.TemporaryDirectory() as scratch:
        trainer = Trainer(
            config, Path(scratch), {}, StopFlag(), progress=False, evaluate_during=False
        )
        trainer.build(resume=False)
        try:
            timestep = float(trainer.venv.get_attr("dt")[0])
            pids = _worker_pids(trainer.venv)
            workers_before, cpu = _workers_cpu_s(pids), time.process_time()
            start = time.perf_counter()
            trainer.learn(resume=False)
            wall = time.perf_counter() - start
            cpu, workers_after = time.process_time() - cpu, _workers_cpu_s(pids)
        finally:
            trainer.close()
    steps = float(round(trainer.sim_s / timestep))  # sim_s is a sum of whole steps
    if workers_before is not None and workers_after is not None:
        cpu += workers_after - workers_before
    return {
        "physics_steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "env_steps": float(trainer.model.num_timesteps),
        "cpu_s": cpu if workers_before is not None and workers_after is not None else None,
    }


def measure(
    config_path: str, timesteps: int, bare_s: float, overrides: Sequence[str] = ()
) -> Dict[str, Any]:
    """One env's bare rate, PPO rate, bare rate again; the ratio of PPO's to the bare mean."""
    from dogzilla_gait.train.config import TrainConfig, load

    config = load(TrainConfig, config_path, [f"ppo.n_timesteps={timesteps}", *overrides])
    worlds, n_rough = recorded_worlds(config)
    load_before = os.getloadavg()[0]
    before, before_cpu = bare_rate(worlds, bare_s)
    ppo = ppo_rate(config)
    after, after_cpu = bare_rate(worlds, bare_s)
    bare = (before + after) / 2.0
    cpu_ratio = None
    if ppo["cpu_s"]:
        cpu_ratio = ppo["physics_steps"] / ppo["cpu_s"] / ((before_cpu + after_cpu) / 2.0)
    return {
        "config": config_path,
        "env_id": config.env_id,
        "ratio": ppo["steps_per_s"] / bare,
        "ppo_steps_per_s": ppo["steps_per_s"],
        "bare_steps_per_s": bare,
        "bare_before_steps_per_s": before,
        "bare_after_steps_per_s": after,
        "bare_workers": BARE_WORKERS,
        "bare_worlds": len(worlds),
        "bare_rough_worlds": n_rough,
        "bare_physics_steps_per_pass": int(sum(len(ctrl) for _, _, ctrl in worlds)),
        "n_envs": config.ppo.n_envs,
        "vec_env": config.ppo.vec_env,
        "n_steps": config.ppo.n_steps,
        "batch_size": config.ppo.batch_size,
        "n_epochs": config.ppo.n_epochs,
        "ppo_physics_steps": ppo["physics_steps"],
        "ppo_env_steps": ppo["env_steps"],
        "ppo_wall_s": ppo["wall_s"],
        # other work on the cores slows both sides, not always alike: the 1-min load
        # average before and after this env's measurement says how busy they were
        "load_average_1min": [load_before, os.getloadavg()[0]],
        # physics steps per CPU second (PPO: learner and env workers) over the bare
        # loop's, and the share of the two cores PPO's processes used: on cores of its
        # own (the bare loop then keeps both busy) ratio ~ cpu_ratio x ppo_core_share,
        # the rest of a core's time spent waiting
        "cpu_ratio": cpu_ratio,
        "ppo_core_share": None if ppo["cpu_s"] is None else ppo["cpu_s"] / (2 * ppo["wall_s"]),
    }


def measure_all(
    config_paths: Sequence[str], timesteps: int, bare_s: float, overrides: Sequence[str] = ()
) -> Dict[str, Any]:
    """Every config's :func:`measure`; the first one's numbers also at the top level."""
    envs = {}
    for path in config_paths:
        result = measure(path, timesteps, bare_s, overrides)
        envs[result["env_id"]] = result
    first = envs[next(iter(envs))]
    return {**first, "goal_ratio": GOAL_RATIO, "envs": envs}
