"""``DogzillaGait-v1``'s action and observation spaces: what the policy sets and sees.

The action is a few gait parameters, each mapped linearly from [-1, 1] onto its physical
range; the observation is eight normalised readings (their layout travels with an
exported policy, so deploy can build the same vector) and the previous action.
"""

from __future__ import annotations

import math
from typing import Any, Dict, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.actor_net import action_to_values
from dogzilla_gait.policies.gait import PARAM_RANGES, GaitParams, min_period_s
from dogzilla_gait.policies.gait_file import TARGET_SPEED_RANGE_MPS

# Physical range each action component maps onto ([-1, 1] -> [low, high]). Narrower than
# PARAM_RANGES where the wide range only holds useless gaits (feet placed behind where they
# lift, a one-millimetre step).
ACTION_RANGES: Dict[str, Tuple[float, float]] = {
    "xs_mm": (-35.0, 5.0),
    "xg_mm": (-5.0, 35.0),
    "ys_mm": (-18.0, 18.0),
    "yg_mm": (-18.0, 18.0),
    "zn_mm": (90.0, 110.0),
    "zm_mm": (5.0, 30.0),
    "beta": (0.5, 0.9),
    "period_s": (PARAM_RANGES["period_s"][0], 1.2),  # raised to 8 control periods
}
DEFAULT_ACTION_FIELDS: Tuple[str, ...] = ("xs_mm", "xg_mm", "zm_mm", "beta")

# V_ref accepted anywhere (env, evaluator, configs, gait files): TARGET_SPEED_RANGE_MPS,
# m/s, defined once beside the gait-file schema.


def check_number(
    value: Any, what: str, bounds: Tuple[float, float], unit: str, fix: str, fmt: str = "g"
) -> float:
    """``value`` as a float inside ``bounds`` (in ``unit``; the bounds written with
    ``fmt`` in the message); ConfigError naming ``what`` with ``fix`` otherwise."""
    lo, hi = bounds
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and lo <= number <= hi):
        raise ConfigError(
            f"{what} = {value!r} {unit} is outside [{lo:{fmt}}, {hi:{fmt}}] {unit}", fix
        )
    return number


def check_target_speed(value: Any, what: str = "target speed") -> float:
    """``value`` as a float V_ref in m/s; ConfigError when it is outside the accepted range."""
    fix = "give a forward speed such as 0.1 (the gait walks forward only)"
    return check_number(value, what, TARGET_SPEED_RANGE_MPS, "m/s", fix, fmt="")


def check_target_speed_range(
    value: Optional[Sequence[float]],
) -> Optional[Tuple[float, float]]:
    """A (low, high) V_ref range in m/s, each end checked (None stays None: no range)."""
    if value is None:
        return None
    what = "target_speed_range_mps"
    lo, hi = (check_target_speed(v, what) for v in value)
    if lo > hi:
        raise ConfigError(f"{what} {tuple(value)} is reversed", "give (low, high)")
    return lo, hi


# Observation scales: every entry is divided by its scale so a typical value is O(1).
SPEED_SCALE_MPS = 0.2
MARGIN_SCALE_M = 0.05
ANGLE_SCALE_RAD = 0.5
RATE_SCALE_RADPS = 2.0
OBS_BOUND = 10.0


class ObsField(NamedTuple):
    """One observation entry: its reading, unit, the scale it is divided by, and whether
    only the simulator knows it (``privileged``: the robot cannot measure it)."""

    name: str
    unit: str
    scale: float
    privileged: bool


# Entries 0-7 of the observation (the table in DogzillaGaitEnv's docstring); _observation
# builds exactly these, and an exported policy carries them so deploy can build the same.
OBS_FIELDS: Tuple[ObsField, ...] = (
    ObsField("target_speed_mps", "m/s", SPEED_SCALE_MPS, False),
    ObsField("speed_mps", "m/s", SPEED_SCALE_MPS, True),
    ObsField("margin_mean_clipped_m", "m", MARGIN_SCALE_M, True),
    ObsField("roll_rad", "rad", ANGLE_SCALE_RAD, False),
    ObsField("pitch_rad", "rad", ANGLE_SCALE_RAD, False),
    ObsField("gyro_x_rms_radps", "rad/s", RATE_SCALE_RADPS, False),
    ObsField("gyro_y_rms_radps", "rad/s", RATE_SCALE_RADPS, False),
    ObsField("gyro_z_rms_radps", "rad/s", RATE_SCALE_RADPS, False),
)


class ActionMap:
    """The linear map between an action in [-1, 1]^k and the gait parameters it sets.

    Args:
        fields: the parameters the action sets, in order (keys of :data:`ACTION_RANGES`).
        control_period_s: the control period; a ``period_s`` field starts at 8 of them.

    Raises:
        ConfigError: unknown, repeated or no fields.
    """

    def __init__(self, fields: Sequence[str], control_period_s: float) -> None:
        unknown = [name for name in fields if name not in ACTION_RANGES]
        if unknown or not fields or len(set(fields)) != len(fields):
            raise ConfigError(
                f"action_fields {tuple(fields)} is invalid",
                f"choose distinct fields among {', '.join(ACTION_RANGES)}",
            )
        self.fields = tuple(fields)
        self.low = np.array([ACTION_RANGES[f][0] for f in self.fields])
        self.high = np.array([ACTION_RANGES[f][1] for f in self.fields])
        if "period_s" in self.fields:  # every cycle gets 8 control periods or more
            i = self.fields.index("period_s")
            self.low[i] = max(self.low[i], min_period_s(control_period_s))

    def to_params(self, action: np.ndarray, base: GaitParams) -> GaitParams:
        """``base`` with the fields the action sets (clipped into the box first)."""
        a = np.asarray(action, dtype=float).reshape(-1)
        values = action_to_values(a, self.low, self.high)
        changes = dict(zip(self.fields, values.tolist()))  # plain floats
        if "zm_mm" in changes or "zn_mm" in changes:
            zn = changes.get("zn_mm", base.zn_mm)
            lowest = zn - PARAM_RANGES["zn_mm"][0]
            changes["zm_mm"] = min(changes.get("zm_mm", base.zm_mm), lowest)
        return base.replace(**changes)

    def to_action(self, params: GaitParams) -> np.ndarray:
        """Inverse of :meth:`to_params` (values outside the box are clipped)."""
        values = np.array([getattr(params, f) for f in self.fields], dtype=float)
        a = 2.0 * (values - self.low) / (self.high - self.low) - 1.0
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def observation_fields(self) -> Tuple[ObsField, ...]:
        """The observation layout, entry by entry (the previous action last, scale 1)."""
        prev = tuple(ObsField(f"prev_action_{f}", "1", 1.0, False) for f in self.fields)
        return OBS_FIELDS + prev
