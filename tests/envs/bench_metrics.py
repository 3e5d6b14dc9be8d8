"""Where an env step's time goes: MuJoCo's rollout, the metrics, the margin, the slip, ctrl.

Run from the repository root: ``nice python -m tests.envs.bench_metrics [--cycles 30]``.
Prints two splits of ``env.step`` with the default action: cProfile's cumulative CPU times
(which charge Python's per-call overhead to the many small numpy calls of the metrics,
so they overstate them against the one C call of the rollout) and CPU time
(``time.process_time``, medians of alternating rounds, less disturbed by other jobs), with
the metrics timed both inside ``env.step`` (right after MuJoCo's rollout, where each numpy
call costs about twice what it costs when the same call is repeated) and alone; and the
CPU time of a step without its physics (the rollout replaced by its recorded output).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from typing import Dict, List

import numpy as np

from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.envs.sim import Simulation


def _env() -> DogzillaGaitEnv:
    env = DogzillaGaitEnv(max_cycles=10**9)
    env.reset(seed=0)
    for _ in range(3):  # past the step from standing
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    return env


def profile_split(cycles: int) -> None:
    """cProfile over ``cycles`` steps: cumulative time of each part, % of the step."""
    env = _env()
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    # CPU time, not wall time: on a shared machine other jobs would stretch both sides.
    profiler = cProfile.Profile(time.process_time)
    profiler.enable()
    for _ in range(cycles):
        env.step(action)
    profiler.disable()
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]

    def cumulative(function: str, file: str = "") -> float:
        return sum(v[3] for k, v in stats.items() if k[2] == function and file in k[0])

    step = cumulative("step", "gait_env")
    parts = {
        "rollout (MuJoCo)": cumulative("<built-in method mujoco._rollout.rollout>"),
        "metrics": cumulative("_metrics"),
        "  margin": cumulative("static_stability_margin_rows"),
        "  slip": cumulative("foot_slip_rows_m"),
        "ctrl (gait, IK)": cumulative("_cycle_ctrl"),
    }
    print(f"cProfile, {cycles} cycles: step {1000 * step / cycles:.2f} ms per cycle")
    for name, seconds in parts.items():
        print(f"  {name:18s} {100 * seconds / step:5.1f} %")


def cpu_split(cycles: int, rounds: int = 7) -> None:
    """CPU time per call of the step and of its measurement parts, medians of ``rounds``."""
    env = _env()
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    rollout = env.last_rollout
    assert rollout is not None
    states, sensors = rollout["state"], rollout["sensordata"]
    rows = env.sim.unpack_rows(sensors)
    calls = {
        "step": (lambda: env.step(action), cycles),
        "metrics": (lambda: env._metrics(states[0], states, sensors), 10 * cycles),
        "  margin": (lambda: Simulation.stability_margins_rows(rows), 10 * cycles),
        "  slip": (lambda: env.sim.foot_slip_rows_m(rows, env.dt), 10 * cycles),
    }
    times: Dict[str, List[float]] = {name: [] for name in calls}
    for _ in range(rounds):
        for name, (call, n) in calls.items():
            start = time.process_time()
            for _ in range(n):
                call()
            times[name].append((time.process_time() - start) / n)
    step = float(np.median(times["step"]))
    print(f"CPU time: step {1000 * step:.2f} ms per cycle")
    inside = _metrics_inside_step(env, action, cycles)
    print(f"  {'metrics in step':18s} {100 * inside / step:5.1f} %   ({1000 * inside:.2f} ms)")
    for name in list(calls)[1:]:
        seconds = float(np.median(times[name]))
        print(f"  {name:18s} {100 * seconds / step:5.1f} %   ({1000 * seconds:.2f} ms, alone)")


def _metrics_inside_step(env: DogzillaGaitEnv, action: np.ndarray, cycles: int) -> float:
    """Median CPU time of the metrics as ``env.step`` calls them, right after the rollout."""
    spent: List[float] = []
    metrics = env._metrics

    def timed(*args: np.ndarray):
        start = time.process_time()
        result = metrics(*args)
        spent.append(time.process_time() - start)
        return result

    env._metrics = timed  # type: ignore[method-assign]
    try:
        for _ in range(cycles):
            env.step(action)
    finally:
        del env._metrics  # the class's method again
    return float(np.median(spent))


def overhead_split(cycles: int, rounds: int = 5) -> None:
    """CPU time of ``env.step`` with MuJoCo's rollout replaced by its recorded output.

    Everything the env does around the physics (action to gait, targets, metrics, reward,
    observation, info), warm: the same calls right after a real rollout cost about twice
    as much (see :func:`_metrics_inside_step`).
    """
    env = _env()
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    rollout = env.last_rollout
    assert rollout is not None
    recorded = (rollout["state"], rollout["sensordata"])
    env.sim.rollout = lambda *args: recorded  # type: ignore[method-assign]
    times = []
    for _ in range(rounds):
        start = time.process_time()
        for _ in range(10 * cycles):
            env.step(action)
        times.append((time.process_time() - start) / (10 * cycles))
    print(f"CPU time of a step without its physics: {1e6 * float(np.median(times)):.0f} us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=30)
    args = parser.parse_args()
    profile_split(args.cycles)
    cpu_split(args.cycles)
    overhead_split(args.cycles)


if __name__ == "__main__":
    main()
