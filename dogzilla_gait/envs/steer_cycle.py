"""A steered cycle of ``DogzillaSteer-v0``, as pure functions: the row, its strokes, the twist.

What the steering env and the steering search share without a simulator: a table row's
numeric fields (:data:`~dogzilla_gait.policies.command_table.ROW_FIELDS`) as a gait and
each leg's strokes for a command (thesis eqs. 13, 29-31 per leg), whether deploy could
send them (LEG_LIMIT, the servos' joint-speed continuity), the box the action and the
search draw rows from, the planar twist between two base poses and the path a command
walks from a start pose.
"""

from __future__ import annotations

import math
from typing import Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.errors import ConfigError, ParameterError
from dogzilla_gait.policies.command_table import GAIN_RANGE, ROW_FIELDS
from dogzilla_gait.policies.gait import PARAM_RANGES, GaitParams, LegStrokes, min_period_s
from dogzilla_gait.policies.servo_speed import joint_step_limit_rad, max_cycle_joint_step_rad
from dogzilla_gait.policies.steer import Twist, leg_strokes, stroke_excess_mm

# Physical range of each row field an action or a search draws ([-1, 1] -> [low, high]);
# period_s starts at 8 control periods (raised per env).
ROW_RANGES: Dict[str, Tuple[float, float]] = {
    "x_centre_mm": (-15.0, 15.0),
    "y_centre_mm": (-8.0, 8.0),
    "zn_mm": (90.0, 110.0),
    "zm_mm": (5.0, 30.0),
    "beta": (0.5, 0.9),
    "period_s": (PARAM_RANGES["period_s"][0], 1.2),
    "gain_vx": GAIN_RANGE,
    "gain_vy": GAIN_RANGE,
    "gain_wz": GAIN_RANGE,
}
# The row fields an action sets by default: all but the stroke centre and stance height.
DEFAULT_STEER_FIELDS: Tuple[str, ...] = ROW_FIELDS[ROW_FIELDS.index("zm_mm") :]
# The largest command box the env and the search accept: vx, vy (m/s), wz (rad/s).
COMMAND_LIMITS: Tuple[Tuple[float, float], ...] = ((-0.5, 0.5), (-0.3, 0.3), (-3.0, 3.0))
COMMAND_NAMES: Tuple[str, str, str] = ("vx_mps", "vy_mps", "wz_radps")


# A row may ask at most this share of the servo speed (row_strokes).
SERVO_HEADROOM = 0.85


def check_steer_fields(fields: Sequence[str]) -> Tuple[str, ...]:
    """Distinct row fields (keys of :data:`ROW_RANGES`), at least one.

    Raises:
        ConfigError: unknown, repeated or no fields.
    """
    if not fields or len(set(fields)) != len(fields) or set(fields) - set(ROW_RANGES):
        raise ConfigError(
            f"action_fields {tuple(fields)} is invalid",
            f"choose distinct fields among {', '.join(ROW_FIELDS)}",
        )
    return tuple(fields)


def check_command_box(
    box: Sequence[Sequence[float]], where: str
) -> Tuple[Tuple[float, float], ...]:
    """A (low, high) range per command axis inside :data:`COMMAND_LIMITS`.

    Raises:
        ConfigError: a range outside the limits, reversed or not finite (axis named).
    """
    out = []
    for name, (lo_lim, hi_lim), bounds in zip(COMMAND_NAMES, COMMAND_LIMITS, box):
        lo, hi = (float(b) for b in bounds)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo_lim <= lo <= hi <= hi_lim):
            raise ConfigError(
                f"{where}: {name} range [{lo:g}, {hi:g}] is not inside [{lo_lim:g}, {hi_lim:g}]",
                f"give {name} as [low, high] with {lo_lim:g} <= low <= high <= {hi_lim:g}",
            )
        out.append((lo, hi))
    return tuple(out)


def row_gait(values: Mapping[str, float], gait: str, shape: str, phase_order: str) -> GaitParams:
    """The gait of a table row: its strokes centred at (x_centre, y_centre), no stroke of
    its own (the strokes come from the command, :func:`row_strokes`).

    The step height is capped so the lifted foot stays inside LEG_LIMIT (as the gait
    env's action map caps it).
    """
    x, y, zn = values["x_centre_mm"], values["y_centre_mm"], values["zn_mm"]
    zm = min(values["zm_mm"], zn - PARAM_RANGES["zn_mm"][0])
    return GaitParams(
        **{"xs_mm": x, "xg_mm": x, "ys_mm": y, "yg_mm": y, "zn_mm": zn, "zm_mm": zm},
        beta=values["beta"],
        period_s=values["period_s"],
        gait=gait,
        shape=shape,
        phase_order=phase_order,
    )


def scaled_command(command: Twist, values: Mapping[str, float]) -> Twist:
    """The twist the strokes are made for: the command scaled per axis by the row's gains
    (the correction for what slip takes from a stroke)."""
    return Twist(
        command.vx_mps * values["gain_vx"],
        command.vy_mps * values["gain_vy"],
        command.wz_radps * values["gain_wz"],
    )


def row_strokes(
    params: GaitParams, command: Twist, values: Mapping[str, float], sample_period_s: float
) -> Tuple[Optional[LegStrokes], str]:
    """Each leg's strokes for ``command`` under a row, or None and why it is refused.

    The strokes (thesis eq. 13 stroke time, eqs. 29-31 per leg) must stay inside LEG_LIMIT
    and every joint step between two samples ``sample_period_s`` apart inside
    SERVO_HEADROOM of what the servos follow
    (:func:`~dogzilla_gait.policies.servo_speed.max_cycle_joint_step_rad`): a row at the
    very limit would leave deploy no room to change to its neighbour or to correct the
    heading at a cycle boundary.
    """
    try:
        strokes = leg_strokes(params, scaled_command(command, values))
    except ParameterError as exc:
        return None, exc.cause
    step = max_cycle_joint_step_rad(params, sample_period_s, strokes=strokes)
    share = step / float(joint_step_limit_rad(sample_period_s))
    if share > SERVO_HEADROOM:
        return None, (
            f"a joint turns {share:.3f} x as far per {sample_period_s:g} s sample as the "
            f"servos follow (at most {SERVO_HEADROOM:g} x leaves room for changes)"
        )
    return strokes, ""


def row_excess(
    params: GaitParams, command: Twist, values: Mapping[str, float], sample_period_s: float
) -> float:
    """How far past deploy's limits a row's strokes for ``command`` are, 0 when
    :func:`row_strokes` sends them: the farthest stroke end outside LEG_LIMIT in cm, else
    the share of the servo speed over SERVO_HEADROOM (a search refusing rows can climb back
    inside along it)."""
    strokes = leg_strokes(params, scaled_command(command, values), check=False)
    outside_mm = stroke_excess_mm(strokes)
    if outside_mm > 0.0:
        return outside_mm / 10.0
    step = max_cycle_joint_step_rad(params, sample_period_s, strokes=strokes)
    return max(step / float(joint_step_limit_rad(sample_period_s)) - SERVO_HEADROOM, 0.0)


def row_box(fields: Sequence[str], control_period_s: float) -> Tuple[np.ndarray, np.ndarray]:
    """The low and high ends of ``fields`` (:data:`ROW_RANGES`, the period raised to 8
    control periods)."""
    low = np.array([ROW_RANGES[f][0] for f in fields])
    high = np.array([ROW_RANGES[f][1] for f in fields])
    if "period_s" in fields:
        i = list(fields).index("period_s")
        low[i] = max(low[i], min_period_s(control_period_s))
    return low, high


def body_twist(pose0: Sequence[float], pose1: Sequence[float], duration_s: float) -> Twist:
    """The planar twist between two base poses ``(x, y, yaw)`` (m, rad) over ``duration_s``.

    The displacement is rotated into the heading at the start (body frame: x forward, y
    left); the yaw change is wrapped into (-pi, pi] (a cycle turns less than half a turn).
    """
    x0, y0, yaw0 = pose0
    dx, dy = pose1[0] - x0, pose1[1] - y0
    c, s = math.cos(yaw0), math.sin(yaw0)
    dyaw = wrap_angle(pose1[2] - yaw0)
    return Twist((dx * c + dy * s) / duration_s, (dy * c - dx * s) / duration_s, dyaw / duration_s)


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (-pi, pi]."""
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


def commanded_pose(
    command: Twist, pose0: Sequence[float], t_s: float
) -> Tuple[float, float, float]:
    """Where ``command`` (held, body frame) takes the base from ``pose0`` in ``t_s``.

    The body frame turns at wz, so its velocity in the world is R(yaw(t)) (vx, vy) with
    yaw(t) = yaw0 + wz t, integrated in closed form (an arc; a line when wz = 0).
    """
    x0, y0, yaw0 = pose0
    vx, vy, wz = command.vx_mps, command.vy_mps, command.wz_radps
    yaw = yaw0 + wz * t_s
    if abs(wz) < 1e-12:
        c, s = math.cos(yaw0), math.sin(yaw0)
        return x0 + (vx * c - vy * s) * t_s, y0 + (vx * s + vy * c) * t_s, yaw
    ds, dc = math.sin(yaw) - math.sin(yaw0), math.cos(yaw) - math.cos(yaw0)
    return x0 + (vx * ds + vy * dc) / wz, y0 + (vy * ds - vx * dc) / wz, yaw
