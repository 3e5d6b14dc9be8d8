"""``dogzilla-gait bench env``: the env's physics steps per second against raw ``mj_step``."""

from __future__ import annotations

import argparse
import time


def configure_bench_env(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench env``."""
    parser.add_argument("--cycles", type=int, default=20, help="env cycles to time")
    parser.add_argument("--repeats", type=int, default=3, help="alternating timing rounds")
    parser.add_argument("--json", help="write raw_steps_per_s, env_steps_per_s, ratio here")


def run_bench_env(args: argparse.Namespace) -> int:
    """Raw ``mj_step`` throughput against the env's physics steps per second, one process.

    Both sides do the same physics: the env walks ``--cycles`` cycles from ``home``, and
    the raw loop replays exactly the joint targets the env sent, from the same state, with
    nothing but ``data.ctrl[:] = row; mj_step`` per step. Rounds alternate so machine
    noise hits both alike; the medians are compared. Both clocks are reported: wall time,
    and this process's CPU time, which other jobs sharing the cores do not inflate (the
    ratio to quote on a shared machine).
    """
    import mujoco
    import numpy as np

    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

    env = DogzillaGaitEnv(max_cycles=10**9)
    model = env.model
    data = mujoco.MjData(model)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    raw_rates, env_rates, raw_cpu, env_cpu = [], [], [], []
    steps = 0
    for _ in range(max(1, args.repeats)):
        env.reset(seed=0)
        start_state = env.sim.get_state(model, env.data)
        start_ctrl = env.data.ctrl.copy()
        sent = []
        steps = 0
        start, cpu = time.perf_counter(), time.process_time()
        for _ in range(args.cycles):
            env.step(action)
            steps += len(env.last_rollout["ctrl"])
            sent.append(env.last_rollout["ctrl"])
        env_rates.append(steps / (time.perf_counter() - start))
        env_cpu.append(steps / max(time.process_time() - cpu, 1e-9))
        ctrl = np.concatenate(sent)
        env.sim.set_state(model, data, start_state, start_ctrl)
        start, cpu = time.perf_counter(), time.process_time()
        for row in ctrl:
            data.ctrl[:] = row
            mujoco.mj_step(model, data)
        raw_rates.append(len(ctrl) / (time.perf_counter() - start))
        raw_cpu.append(len(ctrl) / max(time.process_time() - cpu, 1e-9))
    raw = float(np.median(raw_rates))
    env_rate = float(np.median(env_rates))
    cpu_ratio = float(np.median(env_cpu)) / float(np.median(raw_cpu))
    result = {
        "raw_steps_per_s": raw,
        "env_steps_per_s": env_rate,
        "ratio": env_rate / raw,
        "cpu_ratio": cpu_ratio,
        "physics_steps": steps,
        "cycles": args.cycles,
        "repeats": args.repeats,
    }
    print(f"raw mj_step loop  {raw:12.0f} steps/s")
    print(f"env step()        {env_rate:12.0f} physics steps/s")
    print(f"ratio env/raw     {result['ratio']:12.3f}   (same model, state and targets)")
    print(f"ratio in CPU time {cpu_ratio:12.3f}   (this process only: what to quote when shared)")
    if args.json:
        write_json_atomic(args.json, result, overwrite=True)
    env.close()
    return 0
