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
# Margins are the true (unclipped) static stability margin over the physics steps with a
# foot on the ground; the reward's clipped mean has its own name.
MARGIN_MEAN = "stability_margin_mean_m"  # static stability margin, mean over cycles
MARGIN_MIN = "stability_margin_min_m"  # and its minimum
MARGIN_MEAN_CLIPPED = "stability_margin_mean_clipped_m"  # the mean the reward uses
AIRBORNE = "airborne_fraction"  # share of physics steps with no foot down
MAX_TILT = "max_tilt_deg"
FALLS = "falls"  # episodes that ended early
EPISODES = "episodes"
COST_OF_TRANSPORT = "cost_of_transport"
KINEMATIC_SPEED = "kinematic_speed_mps"  # stride / period: what the feet command
# Sliding at the feet's contact points per foot and cycle (rolling does not count; see
# envs.sim.contact_slip_m).
CONTACT_SLIP = "contact_slip_mm"

# The keys every metrics object has (also the top level of the JSON).
METRIC_KEYS = (
    MEAN_SPEED,
    TARGET_SPEED,
    SPEED_ERROR_RMS,
    MARGIN_MEAN,
    MARGIN_MIN,
    MARGIN_MEAN_CLIPPED,
    AIRBORNE,
    MAX_TILT,
    FALLS,
    EPISODES,
    COST_OF_TRANSPORT,
    KINEMATIC_SPEED,
    CONTACT_SLIP,
)

# Details beside them: mean reward per cycle, and the evaluator's warnings (text).
MEAN_REWARD = "mean_reward"
FLAGS = "flags"
