"""Fixed-gait evaluation: run a parameter set in the env and report what it achieved.

The same function scores the thesis baseline, a search result and a trained policy's
chosen parameters, so every comparison in this project is made with one yardstick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from dogzilla_gait.envs import metrics
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import GaitFile

GRAVITY_MPS2 = 9.81
# The evaluator flags a result when the body moves much faster than the feet command
# (the simulation "walks", not the gait) or when the feet slide on the ground.
SPEED_EXCESS_FACTOR = 1.5
SPEED_EXCESS_MARGIN_MPS = 0.02
SLIP_FLAG_MM = 10.0

# Called with (observation, params of the last cycle) -> params: lets a policy choose per cycle.
Chooser = Callable[[np.ndarray, GaitParams], GaitParams]


def evaluate_params(
    env: Any,
    params: GaitParams,
    target_speed_mps: float,
    episodes: int = 1,
    seed: int = 0,
    cycles: Optional[int] = None,
    warmup_cycles: int = 1,
    chooser: Optional[Chooser] = None,
    progress: Optional[Callable[[int], None]] = None,
) -> Dict[str, Any]:
    """Run ``episodes`` episodes of one gait at one target speed.

    Args:
        env: a :class:`~dogzilla_gait.envs.gait_env.DogzillaGaitEnv` (unwrapped).
        params: the gait (used every cycle unless ``chooser`` picks another).
        target_speed_mps: V_ref for the tracking error.
        episodes: number of episodes (seeds ``seed``, ``seed + 1``, ...).
        seed: first episode seed.
        cycles: cycles per episode (default: the env's ``max_cycles``).
        warmup_cycles: first cycles of each episode left out of the speed and margin
            statistics (the step from standing into the gait).
        chooser: optional ``(obs, params) -> params`` called before every cycle.
        progress: optional callback called with the number of cycles just run.

    Returns:
        The metrics dict (keys :data:`~dogzilla_gait.envs.metrics.METRIC_KEYS` plus
        details); speeds m/s, margins m.
    """
    n_cycles = int(cycles or env.max_cycles)
    tally = _Tally()
    for episode in range(int(episodes)):
        _run_episode(
            env,
            params,
            target_speed_mps,
            seed + episode,
            n_cycles,
            warmup_cycles,
            chooser,
            progress,
            tally,
        )
    return summarize(
        target_speed_mps=target_speed_mps,
        speeds=tally.speeds,
        margins=tally.margins,
        margins_clipped=tally.margins_clipped,
        airborne=tally.airborne,
        margin_min=tally.margin_min,
        tilt=tally.tilt,
        slips=tally.slips,
        energy=tally.energy,
        distance=tally.distance,
        mass_kg=env.sim.total_mass_kg,
        falls=tally.falls,
        episodes=int(episodes),
        kinematic=tally.kinematic,
        rewards=tally.rewards,
        reasons=tally.reasons,
        params=params,
    )


@dataclass
class _Tally:
    """What the cycles of every episode add up to: the inputs of :func:`summarize`."""

    speeds: List[float] = field(default_factory=list)
    margins: List[float] = field(default_factory=list)
    margins_clipped: List[float] = field(default_factory=list)
    airborne: List[float] = field(default_factory=list)
    margin_min: float = math.inf
    tilt: float = 0.0
    slips: List[float] = field(default_factory=list)
    energy: float = 0.0
    distance: float = 0.0
    falls: int = 0
    rewards: List[float] = field(default_factory=list)
    reasons: List[str] = field(default_factory=list)
    kinematic: List[float] = field(default_factory=list)

    def add_cycle(self, reward: float, info: Dict[str, Any], scored: bool) -> None:
        """Add one cycle's step (its speed and margins only when ``scored``, past warm-up)."""
        self.rewards.append(float(reward))
        self.kinematic.append(float(info["kinematic_speed_mps"]))
        if "speed_mps" not in info:
            return
        self.tilt = max(self.tilt, float(info["tilt_max_deg"]))
        self.margin_min = min(self.margin_min, float(info["margin_min_m"]))
        self.energy += float(info["energy_j"])
        self.distance += float(info["distance_m"])
        if scored:
            self.speeds.append(float(info["speed_mps"]))
            self.margins.append(float(info["margin_mean_m"]))
            self.margins_clipped.append(float(info["margin_mean_clipped_m"]))
            self.airborne.append(float(info["airborne_fraction"]))
            self.slips.append(float(info["contact_slip_mm"]))


def _run_episode(
    env: Any,
    params: GaitParams,
    target_speed_mps: float,
    seed: int,
    n_cycles: int,
    warmup_cycles: int,
    chooser: Optional[Chooser],
    progress: Optional[Callable[[int], None]],
    tally: _Tally,
) -> None:
    """One episode from a reset with ``seed``, cycle by cycle into ``tally`` until a fall."""
    obs, _ = env.reset(seed=seed, options={"target_speed_mps": target_speed_mps})
    current = params
    for cycle in range(n_cycles):
        if chooser is not None:
            current = chooser(obs, current)
        obs, reward, terminated, truncated, info = env.step_params(current)
        if progress is not None:
            progress(1)
        tally.add_cycle(reward, info, cycle >= warmup_cycles)
        if terminated:
            tally.falls += 1
            tally.reasons.append(str(info.get("termination_reason", "fall")))
            break


def summarize(
    target_speed_mps: float,
    speeds: Sequence[float],
    margins: Sequence[float],
    margins_clipped: Sequence[float],
    airborne: Sequence[float],
    margin_min: float,
    tilt: float,
    slips: Sequence[float],
    energy: float,
    distance: float,
    mass_kg: float,
    falls: int,
    episodes: int,
    kinematic: Sequence[float],
    rewards: Sequence[float],
    reasons: Sequence[str],
    params: GaitParams,
) -> Dict[str, Any]:
    """Aggregate per-cycle numbers into the evaluator's metrics (see envs.metrics).

    ``margins`` are the cycles' unclipped mean margins, ``margins_clipped`` the clipped
    ones, ``airborne`` their airborne fractions, ``slips`` their contact slips (mm).
    """
    v = np.asarray(speeds, dtype=float)
    mean_speed = float(v.mean()) if v.size else 0.0
    rms = float(np.sqrt(np.mean((v - target_speed_mps) ** 2))) if v.size else abs(target_speed_mps)
    kin = float(np.mean(kinematic)) if len(kinematic) else params.kinematic_speed_mps
    slip = float(np.mean(slips)) if len(slips) else 0.0
    cot = energy / (mass_kg * GRAVITY_MPS2 * distance) if distance > 1e-6 else None
    flags = []
    if mean_speed > SPEED_EXCESS_FACTOR * abs(kin) + SPEED_EXCESS_MARGIN_MPS:
        flags.append(
            f"measured speed {mean_speed:.3f} m/s is far above the kinematic {kin:.3f} m/s: "
            "the simulation moves the body, not the gait"
        )
    if slip > SLIP_FLAG_MM:
        flags.append(f"feet slide {slip:.1f} mm per cycle at their contact points")
    return {
        metrics.MEAN_SPEED: mean_speed,
        metrics.TARGET_SPEED: float(target_speed_mps),
        metrics.SPEED_ERROR_RMS: rms,
        metrics.MARGIN_MEAN: _mean(margins),
        metrics.MARGIN_MIN: float(margin_min) if math.isfinite(margin_min) else None,
        metrics.MARGIN_MEAN_CLIPPED: _mean(margins_clipped),
        metrics.AIRBORNE: _mean(airborne),
        metrics.MAX_TILT: float(tilt),
        metrics.FALLS: int(falls),
        metrics.EPISODES: int(episodes),
        metrics.COST_OF_TRANSPORT: cot,
        metrics.KINEMATIC_SPEED: kin,
        metrics.CONTACT_SLIP: slip,
        metrics.MEAN_REWARD: float(np.mean(rewards)) if len(rewards) else None,
        "cycles": len(rewards),
        "termination_reasons": sorted(set(reasons)),
        metrics.FLAGS: flags,
        "params": params.to_dict(),
    }


def _mean(values: Sequence[float]) -> Optional[float]:
    return float(np.mean(values)) if len(values) else None


def evaluate_gait_file(
    gait: GaitFile,
    target_speeds: Sequence[float],
    episodes: int = 1,
    seed: int = 0,
    cycles: int = 10,
    env_kwargs: Optional[Dict[str, Any]] = None,
    progress: Optional[Callable[[int], None]] = None,
) -> Dict[str, Any]:
    """Evaluate a gait file at one or several target speeds.

    The first speed's metrics sit at the top level; with several speeds every speed's
    metrics are also under ``per_speed`` (a list, in the order given).
    """
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

    kwargs = dict(env_kwargs or {})
    kwargs.setdefault("max_cycles", cycles)
    env = DogzillaGaitEnv(control_period_s=gait.sample_period_s, **kwargs)
    try:
        results = [
            evaluate_params(
                env,
                gait.params_for_speed(speed),
                speed,
                episodes=episodes,
                seed=seed,
                cycles=cycles,
                progress=progress,
            )
            for speed in target_speeds
        ]
    finally:
        env.close()
    report: Dict[str, Any] = dict(results[0])
    if len(results) > 1:
        report["per_speed"] = results
    report["model_hash"] = gait.model_hash
    return report
