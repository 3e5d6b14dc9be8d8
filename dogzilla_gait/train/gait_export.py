"""A policy's deployable gait: its steady state at every evaluation speed, as a gait file.

Training writes the run's ``best_gait.json`` with it and ``dogzilla-gait export`` writes
the same document to a path of the user's choosing.
"""

from __future__ import annotations

from typing import Any, Dict, Optional

from dogzilla_gait.envs import metrics as metric_names
from dogzilla_gait.train import policy
from dogzilla_gait.train.config import TrainConfig
from dogzilla_gait.train.vec_env import eval_env


def export_gait_doc(
    model: Any, normalizer: Optional[policy.ObsNormalizer], config: TrainConfig, source: str
) -> Dict[str, Any]:
    """The gait-file document of a policy: its steady state at every eval target speed."""
    env = eval_env(config)
    try:
        ex = config.gait_export
        chooser = policy.policy_chooser(model, normalizer, env)
        table = []
        policy_metrics = {}
        for v in config.eval.target_speeds_mps:
            params, metrics = policy.steady_state_params(
                env,
                chooser,
                v,
                seed=config.eval.seed,
                cycles=ex.cycles,
                average_last=ex.average_last,
            )
            table.append((float(v), params))
            policy_metrics[f"{v:.3f}"] = {
                metric_names.SPEED_ERROR_RMS: metrics[metric_names.SPEED_ERROR_RMS],
                metric_names.FALLS: metrics[metric_names.FALLS],
            }
    finally:
        env.close()
    return policy.gait_document(
        table,
        calibration=config.env_kwargs().get("calibration"),
        sample_period_s=config.env.control_period_s,
        source=source,
        metadata={
            "policy_run_metrics": policy_metrics,
            "steady_state": {"cycles": ex.cycles, "average_last": ex.average_last},
        },
        eval_speeds=config.eval.target_speeds_mps,
        eval_episodes=config.eval.episodes,
        eval_seed=config.eval.seed,
        eval_cycles=config.eval.cycles,
    )
