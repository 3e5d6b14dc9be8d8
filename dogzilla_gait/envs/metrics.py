"""The metric vocabulary: the names under which the evaluator reports a gait's results.

:func:`~dogzilla_gait.envs.evaluate.evaluate_params` writes a metrics dict with these keys
(also the top level of ``evaluation.json`` and each ``best_gait.json`` row's ``metrics``);
every reader (tables, report, learning curve, bench, gait export) takes the names from
here, so a renamed metric is renamed once. Units are in the names.
"""

from __future__ import annotations

MEAN_SPEED = "mean_speed_mps"  # mean forward speed per scored cycle
TARGET_SPEED = "target_speed_mps"  # V_ref of the evaluation
SPEED_ERROR_RMS = "speed_error_rms_mps"  # rms of (cycle speed - V_ref)
MARGIN_MEAN = "stability_margin_mean_m"  # static stability margin, mean over cycles
MARGIN_MIN = "stability_margin_min_m"  # and its minimum
MAX_TILT = "max_tilt_deg"
FALLS = "falls"  # episodes that ended early
EPISODES = "episodes"
COST_OF_TRANSPORT = "cost_of_transport"
KINEMATIC_SPEED = "kinematic_speed_mps"  # stride / period: what the feet command
FOOT_SLIP = "foot_slip_mm"  # foot travel while in contact, per cycle

# The keys every metrics object has (also the top level of the JSON).
METRIC_KEYS = (
    MEAN_SPEED,
    TARGET_SPEED,
    SPEED_ERROR_RMS,
    MARGIN_MEAN,
    MARGIN_MIN,
    MAX_TILT,
    FALLS,
    EPISODES,
    COST_OF_TRANSPORT,
    KINEMATIC_SPEED,
    FOOT_SLIP,
)

# Details beside them: mean reward per cycle, and the evaluator's warnings (text).
MEAN_REWARD = "mean_reward"
FLAGS = "flags"
