"""``dogzilla-gait bench env``: each env's physics steps per second against raw ``mj_step``."""

from __future__ import annotations

import argparse
import time
from typing import Any, Callable, Dict, List


def configure_bench_env(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench env``."""
    parser.add_argument("--cycles", type=int, default=20, help="DogzillaGait-v1 cycles to time")
    parser.add_argument(
        "--ticks", type=int, default=1000, help="DogzillaResidual-v0 control ticks to time"
    )
    parser.add_argument("--repeats", type=int, default=3, help="alternating timing rounds")
    parser.add_argument(
        "--env",
        choices=("gait", "residual", "all"),
        default="all",
        help="which env to time (default both)",
    )
    parser.add_argument("--json", help="write raw_steps_per_s, env_steps_per_s, ratio here")


def _time_env(env: Any, steps: int, action: Any, repeats: int) -> Dict[str, Any]:
    """Physics steps/s of ``env.step(action)`` x ``steps`` and of a bare loop, interleaved.

    Both sides do the same physics: the env walks from ``home``, and the raw loop, from
    the same start state in its own ``MjData``, replays exactly the joint targets the env
    applied, with nothing but ``data.ctrl[:] = row; mj_step``; after every env step it
    replays that step's targets. The two alternate
    step by step (a cycle of the gait env, a tick of the residual env: milliseconds), so
    the machine's speed, which drifts on a shared host over seconds, is the same for both
    sides of each pair. Per round the throughputs are total physics steps over total
    time; the ratio is the median over rounds. Both clocks are reported: wall time, and
    this process's CPU time, which other jobs sharing the cores do not inflate.
    """
    import mujoco
    import numpy as np

    raw_rates: List[float] = []
    env_rates: List[float] = []
    ratios: List[float] = []
    cpu_ratios: List[float] = []
    physics_steps = 0
    for _ in range(max(1, repeats)):
        env.reset(seed=0)
        model = env.model
        data = mujoco.MjData(model)
        env.sim.set_state(model, data, env.sim.get_state(model, env.data), env.data.ctrl)
        env_s = env_cpu = raw_s = raw_cpu = 0.0
        physics_steps = 0
        for _ in range(steps):
            start, cpu = time.perf_counter(), time.process_time()
            env.step(action)
            env_s += time.perf_counter() - start
            env_cpu += time.process_time() - cpu
            ctrl = env.last_rollout["ctrl"]
            physics_steps += len(ctrl)
            start, cpu = time.perf_counter(), time.process_time()
            for row in ctrl:
                data.ctrl[:] = row
                mujoco.mj_step(model, data)
            raw_s += time.perf_counter() - start
            raw_cpu += time.process_time() - cpu
        env_rates.append(physics_steps / env_s)
        raw_rates.append(physics_steps / raw_s)
        ratios.append(raw_s / env_s)
        cpu_ratios.append(raw_cpu / max(env_cpu, 1e-9))
    # the proof that both sides did the same physics: where each ended
    gap = float(np.max(np.abs(data.qpos - env.data.qpos)))
    return {
        "raw_steps_per_s": float(np.median(raw_rates)),
        "env_steps_per_s": float(np.median(env_rates)),
        "ratio": float(np.median(ratios)),
        "cpu_ratio": float(np.median(cpu_ratios)),
        "ratios": ratios,
        "final_qpos_gap": gap,
        "physics_steps": physics_steps,
        "env_steps": steps,
        "repeats": repeats,
    }


def run_bench_env(args: argparse.Namespace) -> int:
    """Raw ``mj_step`` throughput against each env's physics steps per second, one process."""
    import numpy as np

    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.envs import ENV_ID, RESIDUAL_ENV_ID

    def gait() -> Any:
        from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

        return DogzillaGaitEnv(max_cycles=10**9)

    def residual() -> Any:
        from dogzilla_gait.envs.residual_env import DogzillaResidualEnv

        return DogzillaResidualEnv(max_duration_s=1e9)

    plan: List[tuple] = []
    if args.env in ("gait", "all"):
        plan.append((ENV_ID, gait, args.cycles))
    if args.env in ("residual", "all"):
        plan.append((RESIDUAL_ENV_ID, residual, args.ticks))
    results: Dict[str, Any] = {}
    for env_id, make, steps in plan:
        build: Callable[[], Any] = make
        env = build()
        try:
            action = np.zeros(env.action_space.shape, dtype=np.float32)
            result = _time_env(env, steps, action, args.repeats)
        finally:
            env.close()
        results[env_id] = result
        print(f"{env_id}")
        print(f"  raw mj_step loop  {result['raw_steps_per_s']:12.0f} steps/s")
        print(f"  env step()        {result['env_steps_per_s']:12.0f} physics steps/s")
        spread = f"rounds {min(result['ratios']):.3f}-{max(result['ratios']):.3f}"
        print(f"  ratio env/raw     {result['ratio']:12.3f}   (same physics; {spread})")
        print(f"  ratio in CPU time {result['cpu_ratio']:12.3f}   (this process only)")
    if args.json:
        # One env: its numbers at the top level; both: one entry per env id.
        doc = next(iter(results.values())) if len(results) == 1 else results
        write_json_atomic(args.json, doc, overwrite=True)
    return 0
