"""An env's physics steps per second against a bare ``mj_step`` loop doing the same physics
(``dogzilla-gait bench env``)."""

from __future__ import annotations

import time
from typing import Any, Dict, List


def time_env(env: Any, steps: int, action: Any, repeats: int) -> Dict[str, Any]:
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
