"""Held-out evaluation of a residual policy (DogzillaResidual-v0) during training.

The per-cycle evaluator (:func:`~dogzilla_gait.envs.evaluate.evaluate_params`) replays
gait parameters; a residual policy acts every control tick instead, so it is run here
tick by tick, deterministically, at every evaluation speed on the same seeds, and
reported in the metric vocabulary of :mod:`dogzilla_gait.envs.metrics` so that
``metrics.csv`` and the learning curve read the same as for DogzillaGait-v1 runs.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np

from dogzilla_gait.envs import metrics


def evaluate_residual_episodes(
    act: Any, env: Any, target_speed_mps: float, episodes: int, seed: int, options: Any = None
) -> Dict[str, Any]:
    """Run ``act(obs) -> action`` for ``episodes`` episodes at one speed; its metrics.

    Speeds are scored after the first TG cycle (the start from standing is the same for
    every policy): mean forward speed, rms of the tick speed averaged over each TG cycle
    minus V_ref, mean clipped stability margin of the cycles, largest tilt, falls, and
    the mean reward per tick.
    """
    cycle_speeds: List[float] = []
    margins: List[float] = []
    tilts: List[float] = [0.0]
    rewards: List[float] = []
    falls = 0
    for episode in range(episodes):
        extra = dict(options or {})
        extra["target_speed_mps"] = target_speed_mps
        obs, _ = env.reset(seed=seed + episode, options=extra)
        in_cycle: List[float] = []
        first = True
        while True:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            rewards.append(float(reward))
            if "speed_mps" in info:
                in_cycle.append(info["speed_mps"])
                tilts.append(info["tilt_max_deg"])
            if "cycle_ticks" in info:
                if not first:
                    cycle_speeds.append(float(np.mean(in_cycle)))
                    margins.append(info["cycle_margin_mean_clipped_m"])
                first = False
                in_cycle = []
            if terminated or truncated:
                falls += bool(terminated)
                break
    speeds = np.array(cycle_speeds) if cycle_speeds else np.zeros(1)
    return {
        metrics.TARGET_SPEED: float(target_speed_mps),
        metrics.MEAN_SPEED: float(np.mean(speeds)),
        metrics.SPEED_ERROR_RMS: float(np.sqrt(np.mean((speeds - target_speed_mps) ** 2))),
        metrics.MARGIN_MEAN: float(np.mean(margins)) if margins else None,
        metrics.MAX_TILT: float(max(tilts)),
        metrics.FALLS: falls,
        metrics.EPISODES: episodes,
        metrics.MEAN_REWARD: float(np.mean(rewards)),
    }


def evaluate_residual_policy(
    model: Any, normalizer: Optional[Any], env: Any, config: Any
) -> Dict[str, Any]:
    """Held-out evaluation of the deterministic policy at every eval target speed.

    Returns:
        ``{"score": mean reward per tick over speeds, "per_speed": [metrics, ...]}``.
    """

    def act(obs: np.ndarray) -> np.ndarray:
        x = normalizer(obs) if normalizer is not None else np.asarray(obs, dtype=np.float32)
        action, _ = model.predict(x, deterministic=True)
        return action

    ev = config.eval
    rows = [
        evaluate_residual_episodes(act, env, v, ev.episodes, ev.seed) for v in ev.target_speeds_mps
    ]
    return {"score": float(np.mean([r[metrics.MEAN_REWARD] for r in rows])), "per_speed": rows}
