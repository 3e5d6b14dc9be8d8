"""The measurement of ``dogzilla-gait bench policy``: the numpy actor's time per tick.

On the robot the exported policy is asked once per decision, one observation at a time, by
:meth:`~dogzilla_gait.policies.actor_net.ActorPolicy.act`. This bench times exactly that call
against what the PC side does for the same observation (VecNormalize scaling, then SB3's
``model.predict(deterministic=True)`` on torch), call by call, and checks on the same
observations that both give the same action.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Tuple

import numpy as np

# The per-tick budget of the closed loop on the robot, s.
TICK_BUDGET_S = 1e-3


def _time_calls(call: Callable[[np.ndarray], Any], observations: np.ndarray) -> List[float]:
    times = []
    for obs in observations:
        start = time.perf_counter()
        call(obs)
        times.append(time.perf_counter() - start)
    return times


def bench_policy(
    target: Path, calls: int, rounds: int, model: str, seed: int
) -> Tuple[Any, Dict[str, Any]]:
    """Time the numpy actor and the torch policy per call on the same observations.

    Args:
        target: a training run directory, or a policy file (.npz) naming its run.
        calls: observations timed per side (``bench policy`` asks for 100 or more).
        rounds: alternating rounds the calls are split into, so noise hits both sides.
        model: which saved policy of a run directory (``auto``, ``best``, ``last``).
        seed: seed of the observations.

    Returns:
        The numpy actor and the numbers: median and p99 per call (s), the largest
        action difference, the load average and the tick budget.

    Raises:
        ArtifactError: a policy file that names no run directory.
    """
    import torch

    from dogzilla_gait.errors import ArtifactError
    from dogzilla_gait.policies.actor import load_policy
    from dogzilla_gait.train.policy import load_run
    from dogzilla_gait.train.policy_export import actor_from_run

    if target.suffix.lower() == ".npz":
        actor = load_policy(target)
        source = actor.metadata.get("source") or {}
        if not source.get("run_dir"):
            raise ArtifactError(
                f"{target} names no run directory to compare with",
                "pass the run directory instead: dogzilla-gait bench policy RUN_DIR",
            )
        run = load_run(source["run_dir"], which=source.get("model", "auto"))
    else:
        run = load_run(target, which=model)
        actor = actor_from_run(run)
    # One thread: a tick is one small observation, where extra threads only add overhead.
    torch.set_num_threads(1)
    half_cycle = actor.metadata.get("acts_every") == "half_cycle"
    if half_cycle:
        observations = recorded_command_observations(run, actor, calls, seed)
    else:
        space = run.model.observation_space
        rng = np.random.default_rng(seed)
        observations = rng.uniform(space.low, space.high, size=(calls, space.shape[0]))
        observations = observations.astype(np.float32)
    max_diff = float(np.max(np.abs(actor.act(observations) - run.predict(observations))))

    numpy_s: List[float] = []
    torch_s: List[float] = []
    for chunk in np.array_split(observations, rounds):  # alternate: noise hits both
        numpy_s += _time_calls(actor.act, chunk)
        torch_s += _time_calls(run.predict, chunk)
    result: Dict[str, Any] = {
        "target": str(target),
        "calls": calls,
        "numpy_median_s": float(np.median(numpy_s)),
        "numpy_p99_s": float(np.percentile(numpy_s, 99)),
        "torch_median_s": float(np.median(torch_s)),
        "torch_p99_s": float(np.percentile(torch_s, 99)),
        "max_abs_action_diff": max_diff,
        "load_average_1min": os.getloadavg()[0],
        "cpu_count": os.cpu_count(),
        "tick_budget_s": TICK_BUDGET_S,
    }
    result["ratio_torch_over_numpy"] = result["torch_median_s"] / result["numpy_median_s"]
    if half_cycle:
        decide = command_decision(actor)
        decide_s = [decide(obs) for obs in observations]
        result["decision_median_s"] = float(np.median(decide_s))
        result["decision_p99_s"] = float(np.percentile(decide_s, 99))
    return actor, result


def recorded_command_observations(run: Any, actor: Any, n: int, seed: int) -> np.ndarray:
    """``n`` observations a command policy meets: its env walked by the numpy actor from
    seeded resets (commands and worlds drawn as in training), float32 ``(n, n_obs)``."""
    env = run.config.make_env()
    rows: List[np.ndarray] = []
    try:
        obs, _ = env.reset(seed=seed)
        rows.append(obs)
        while len(rows) < n:
            obs, _, terminated, truncated, _ = env.step(actor.act(obs))
            rows.append(obs)
            if terminated or truncated:
                obs, _ = env.reset()
                rows.append(obs)
    finally:
        env.close()
    return np.asarray(rows[:n], dtype=np.float32)


def command_readings(obs: np.ndarray) -> Tuple[Any, ...]:
    """The readings :func:`~dogzilla_gait.policies.command_obs.command_observation` builds
    ``obs`` from (its scales undone; the yaw change over a half cycle from a yaw of 0)."""
    from dogzilla_gait.policies import command_gait, command_obs

    o = np.asarray(obs, dtype=float)
    command = (o[0] * command_obs.VX_SCALE_MPS, o[1] * command_obs.VY_SCALE_MPS,
               o[2] * command_obs.WZ_SCALE_RADPS)  # fmt: skip
    roll, pitch = np.degrees(o[3:5] * command_obs.ANGLE_SCALE_RAD)
    interval = command_gait.HALF_S
    yaw = float(np.degrees(o[5] * command_obs.RATE_SCALE_RADPS * interval))
    reference = yaw + float(np.degrees(o[6] * command_obs.ANGLE_SCALE_RAD))
    phase = float(np.arctan2(o[7], o[8]) / (2 * np.pi))
    latency = o[9] * command_obs.LATENCY_SCALE_S
    return command, (roll, pitch, yaw), 0.0, reference, interval, phase, o[10:], latency


def command_decision(actor: Any) -> Callable[[np.ndarray], float]:
    """One decision of the command loop on the readings behind ``obs``: the observation,
    the actor, the half cycle's gait (changed from the previous decision's)."""
    from dogzilla_gait.policies import command_gait, command_obs
    from dogzilla_gait.policies.steer import Twist

    state: Dict[str, Any] = {"gait": None, "half": 0}

    def decide(obs: np.ndarray) -> float:
        """The decision's time, s (the readings' reconstruction is not timed)."""
        readings = command_readings(obs)
        twist = Twist(*readings[0])  # the robot builds its commands before the run
        start = time.perf_counter()
        observation = command_obs.command_observation(*readings)
        action = actor.act(observation)
        half = state["half"]
        gait = command_gait.half_cycle_gait(twist, action, state["gait"], half)
        state["gait"], state["half"] = gait, half + 1
        return time.perf_counter() - start

    return decide
