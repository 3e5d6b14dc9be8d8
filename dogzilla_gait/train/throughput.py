"""``dogzilla-gait bench train-throughput``: physics steps/s inside PPO over bare ``mj_step``.

Both sides use the two cores the same way and do the same physics. The bare side is two
worker processes side by side, each replaying, from ``home``, the joint targets a gait
env applied over some cycles (``data.ctrl[:] = row; mj_step``, nothing else); its
throughput is their summed steps over the window they both ran. The PPO side is a real
training run of a config (its vectorised envs, its learner updates), timed over
``learn``, its physics steps counted from the simulated time the envs report. The bare
side is measured before and after the PPO side, and the ratio is PPO's rate over their
mean, so a drift of the machine's speed during the run shows as the two bare numbers
differing.
"""

from __future__ import annotations

import argparse
import multiprocessing
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np

from dogzilla_gait.arguments import require_positive
from dogzilla_gait.errors import ParameterError

DEFAULT_CONFIG = "configs/quickstart.yaml"
BARE_WORKERS = 2
# The goal: PPO keeps at least this share of the bare physics rate of the same cores.
GOAL_RATIO = 0.8


def configure_bench_train_throughput(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bench train-throughput``."""
    parser.add_argument(
        "--config", default=DEFAULT_CONFIG, help=f"the training config (default {DEFAULT_CONFIG})"
    )
    parser.add_argument(
        "--timesteps", type=int, default=4096, help="PPO env steps to time (default 4096)"
    )
    parser.add_argument(
        "--bare-s", type=float, default=10.0, help="seconds each bare measurement runs"
    )
    parser.add_argument("--json", help="write the numbers (ratio, both rates, provenance) here")


def _bare_worker(
    job: Tuple[Any, np.ndarray, np.ndarray, np.ndarray, float],
) -> Tuple[int, float, float]:
    """Replay ``ctrl`` from the start state for ``seconds``: steps done, start and end time."""
    import mujoco

    model, qpos, qvel, ctrl, seconds = job
    data = mujoco.MjData(model)
    steps = 0
    start = time.perf_counter()
    deadline = start + seconds
    while time.perf_counter() < deadline:
        data.qpos[:], data.qvel[:] = qpos, qvel
        mujoco.mj_forward(model, data)
        for row in ctrl:
            data.ctrl[:] = row
            mujoco.mj_step(model, data)
        steps += len(ctrl)
    return steps, start, time.perf_counter()


def bare_rate(
    model: Any, start: Tuple[np.ndarray, np.ndarray], ctrl: np.ndarray, seconds: float
) -> float:
    """Physics steps/s of BARE_WORKERS processes replaying ``ctrl`` side by side."""
    context = multiprocessing.get_context("spawn")
    jobs = [(model, start[0], start[1], ctrl, seconds)] * BARE_WORKERS
    with context.Pool(BARE_WORKERS) as pool:
        results = pool.map(_bare_worker, jobs)
    # each worker's own rate over its own window; side by side, they add up
    return float(sum(steps / (end - begin) for steps, begin, end in results))


def recorded_ctrl(
    env_kwargs: Dict[str, Any], cycles: int = 8
) -> Tuple[Any, Tuple[np.ndarray, np.ndarray], np.ndarray]:
    """A gait env's model, its start state and the joint targets it applied over ``cycles``."""
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

    env = DogzillaGaitEnv(**dict(env_kwargs, max_cycles=10**6))
    try:
        env.reset(seed=0)
        start = (env.data.qpos.copy(), env.data.qvel.copy())
        action = np.zeros(env.action_space.shape, dtype=np.float32)
        rows: List[np.ndarray] = []
        for _ in range(cycles):
            env.step(action)
            rows.append(np.asarray(env.last_rollout["ctrl"], dtype=float))
        return env.model, start, np.concatenate(rows)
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
            start = time.perf_counter()
            trainer.learn(resume=False)
            wall = time.perf_counter() - start
        finally:
            trainer.close()
    steps = float(round(trainer.sim_s / timestep))  # sim_s is a sum of whole steps
    return {
        "physics_steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "env_steps": float(trainer.model.num_timesteps),
    }


def measure(config_path: str, timesteps: int, bare_s: float) -> Dict[str, Any]:
    """Bare, PPO, bare again; the ratio of PPO's rate to the bare mean."""
    from dogzilla_gait.train.config import TrainConfig, load

    config = load(TrainConfig, config_path, [f"ppo.n_timesteps={timesteps}"])
    model, start, ctrl = recorded_ctrl(config.env_kwargs())
    before = bare_rate(model, start, ctrl, bare_s)
    ppo = ppo_rate(config)
    after = bare_rate(model, start, ctrl, bare_s)
    bare = (before + after) / 2.0
    return {
        "config": config_path,
        "ratio": ppo["steps_per_s"] / bare,
        "ppo_steps_per_s": ppo["steps_per_s"],
        "bare_steps_per_s": bare,
        "bare_before_steps_per_s": before,
        "bare_after_steps_per_s": after,
        "bare_workers": BARE_WORKERS,
        "n_envs": config.ppo.n_envs,
        "vec_env": config.ppo.vec_env,
        "ppo_physics_steps": ppo["physics_steps"],
        "ppo_env_steps": ppo["env_steps"],
        "ppo_wall_s": ppo["wall_s"],
    }


def run_bench_train_throughput(args: argparse.Namespace) -> int:
    """Measure and print the ratio; write ``--json`` with the provenance."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.provenance import bench_record

    require_positive("--timesteps", args.timesteps)
    if not args.bare_s > 0:
        raise ParameterError(
            f"--bare-s {args.bare_s} is not a duration", "give seconds > 0, e.g. 10"
        )
    result = measure(args.config, args.timesteps, args.bare_s)
    r = result
    print(f"{args.config}: {r['n_envs']} envs ({r['vec_env']}), {r['ppo_env_steps']:.0f} env steps")
    drift = f"before {r['bare_before_steps_per_s']:.0f}, after {r['bare_after_steps_per_s']:.0f}"
    print(
        f"  bare mj_step, {BARE_WORKERS} workers  {r['bare_steps_per_s']:10.0f} steps/s  ({drift})"
    )
    print(f"  inside PPO                {result['ppo_steps_per_s']:10.0f} physics steps/s")
    print(f"  ratio                     {result['ratio']:10.3f}")
    if args.json:
        passed = int(result["ratio"] >= GOAL_RATIO)
        criterion = f"ratio of physics steps/s inside PPO to the bare loop >= {GOAL_RATIO}"
        record = bench_record("train-throughput", result, passed, 1, criterion)
        write_json_atomic(args.json, record, overwrite=True)
        print(f"wrote {args.json}")
    return 0
