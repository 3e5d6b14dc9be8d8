"""Steering: each leg's stance stroke from a body-twist command (vx, vy, wz).

A supporting foot stays where it is on the ground while the body moves under it, so in
the body frame it moves at minus the ground velocity of the body point above it:
``-(v + w x r)`` for a foot at ``r`` (planar twist: ``v = (vx, vy)``, ``w = wz`` about z).
Over the support the body moves one stroke: the foot goes from touch-down ``(xg, yg)``
back to lift-off ``(xs, ys)``, so ``(xg, yg) - (xs, ys) = (v + w x r) * S`` with ``S`` the
time the body takes to travel one stroke (``beta * T`` for the continuous gait, thesis
eq. 13; ``T`` for the discontinuous gait, eq. 23). The thesis' step function (eqs. 29-31)
then runs along each leg's own stroke, in x and y. ``r`` is the stroke's centre, the
gait's ``((xs + xg) / 2, (ys + yg) / 2)`` in each leg frame.

Straight walking at the gait's own kinematic speed gives back the gait's own stroke, and
:func:`~dogzilla_gait.policies.gait.leg_frame_targets` without strokes is the straight gait.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence, Tuple

import numpy as np

from dogzilla_gait.errors import ParameterError
from dogzilla_gait.policies.gait import GaitParams, LegStrokes
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    LEG_LIMIT_MM,
    LEG_NAMES,
    LegGeometry,
    leg_frame_to_body,
)

TWIST_KEYS: Tuple[str, str, str] = ("vx_mps", "vy_mps", "wz_radps")


@dataclass(frozen=True)
class Twist:
    """A body-twist command in the body frame: forward and left speed, yaw rate.

    Attributes:
        vx_mps: forward speed, m/s (< 0 walks backwards).
        vy_mps: sideways speed, m/s (> 0 to the left).
        wz_radps: yaw rate, rad/s (> 0 turns left, counter-clockwise seen from above).

    Raises:
        ParameterError: a field is not a finite number.
    """

    vx_mps: float = 0.0
    vy_mps: float = 0.0
    wz_radps: float = 0.0

    def __post_init__(self) -> None:
        for name in TWIST_KEYS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise ParameterError(f"{name} must be a number, got {value!r}", f"give {name}")
            if not math.isfinite(value):
                raise ParameterError(f"{name} = {value} is not finite", f"give a finite {name}")

    def as_array(self) -> np.ndarray:
        """``(vx, vy, wz)`` as a float array."""
        return np.array([self.vx_mps, self.vy_mps, self.wz_radps], dtype=float)

    def mirrored(self) -> Twist:
        """The left/right mirror image: ``(vx, -vy, -wz)``."""
        return Twist(self.vx_mps, -self.vy_mps, -self.wz_radps)

    @property
    def is_straight(self) -> bool:
        """True when the command has no sideways speed and no turn."""
        return self.vy_mps == 0.0 and self.wz_radps == 0.0

    @classmethod
    def from_sequence(cls, values: Sequence[float]) -> Twist:
        """From ``(vx, vy, wz)``."""
        vx, vy, wz = (float(v) for v in values)
        return cls(vx, vy, wz)


def stroke_time_s(params: GaitParams) -> float:
    """Time the body takes to travel one stroke, S in the module doc, s.

    Continuous gait: the stroke is ``beta`` of the stride (thesis eq. 13), so ``beta * T``;
    discontinuous: the body moves one stroke per cycle (eq. 23), so ``T``.
    """
    if params.gait == "discontinuous":
        return params.period_s
    return params.beta * params.period_s


def stroke_centres_body_m(
    params: GaitParams, geometry: LegGeometry = DEFAULT_GEOMETRY
) -> np.ndarray:
    """The centre of every leg's stroke on the ground, body frame, ``(4, 2)`` m (x, y)."""
    centre_mm = np.array(
        [(params.xs_mm + params.xg_mm) / 2.0, (params.ys_mm + params.yg_mm) / 2.0, params.zn_mm]
    )
    return leg_frame_to_body(np.tile(centre_mm, (4, 1)), None, geometry)[:, :2]


def foot_ground_velocity(twist: Twist, points_m: np.ndarray) -> np.ndarray:
    """Ground velocity ``v + w x r`` of body points ``(..., 2)`` under the twist, m/s."""
    r = np.asarray(points_m, dtype=float)
    u = np.empty_like(r)
    u[..., 0] = twist.vx_mps - twist.wz_radps * r[..., 1]
    u[..., 1] = twist.vy_mps + twist.wz_radps * r[..., 0]
    return u


def leg_strokes(
    params: GaitParams,
    twist: Twist,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
    check: bool = True,
) -> LegStrokes:
    """Each leg's stroke under ``twist`` (module doc), centred where the gait centres it.

    Raises:
        ParameterError: (``check``) a stroke end leaves the vendor LEG_LIMIT; the leg and
            axis are named.
    """
    centres = stroke_centres_body_m(params, geometry)
    half = foot_ground_velocity(twist, centres) * (stroke_time_s(params) * 1000.0 / 2.0)
    cx = (params.xs_mm + params.xg_mm) / 2.0
    cy = (params.ys_mm + params.yg_mm) / 2.0
    strokes = LegStrokes(cx - half[:, 0], cx + half[:, 0], cy - half[:, 1], cy + half[:, 1])
    if check:
        check_strokes(strokes, twist)
    return strokes


def stroke_excess_mm(strokes: LegStrokes) -> float:
    """How far the farthest stroke end lies outside LEG_LIMIT, mm (0 when all are inside)."""
    worst = 0.0
    for axis, (low_end, high_end) in enumerate(
        ((strokes.xs_mm, strokes.xg_mm), (strokes.ys_mm, strokes.yg_mm))
    ):
        lo, hi = LEG_LIMIT_MM[axis]
        ends = np.concatenate([low_end, high_end])
        worst = max(worst, float(np.max(lo - ends)), float(np.max(ends - hi)))
    return worst


def check_strokes(strokes: LegStrokes, twist: Twist) -> None:
    """Refuse strokes whose ends leave LEG_LIMIT.

    Raises:
        ParameterError: names the leg, the axis and the limit.
    """
    for axis, (low_end, high_end) in enumerate(
        ((strokes.xs_mm, strokes.xg_mm), (strokes.ys_mm, strokes.yg_mm))
    ):
        lo, hi = LEG_LIMIT_MM[axis]
        for leg, a, b in zip(LEG_NAMES, low_end, high_end):
            if min(a, b) < lo - 1e-9 or max(a, b) > hi + 1e-9:
                name = "xy"[axis]
                raise ParameterError(
                    f"the command (vx {twist.vx_mps:g} m/s, vy {twist.vy_mps:g} m/s, wz "
                    f"{twist.wz_radps:g} rad/s) needs leg {leg} to stroke {name} from {a:.1f} to "
                    f"{b:.1f} mm, outside the leg limit [{lo:g}, {hi:g}] mm",
                    "ask a slower command, or a gait with a shorter period or smaller beta",
                )


def implied_twist(
    params: GaitParams, strokes: LegStrokes, geometry: LegGeometry = DEFAULT_GEOMETRY
) -> Twist:
    """The body twist four feet stroking so imply (least squares over the legs).

    Each leg gives two equations ``v + w x r_i = (end - start) / S`` at its stroke's centre
    ``r_i``; with four legs the three unknowns are overdetermined, so a set of strokes that
    no rigid twist makes shows as a residual (not returned; see :func:`twist_residual_mps`).
    """
    _, solver, b = _twist_equations(params, strokes, geometry)
    return Twist.from_sequence(solver @ b)


def twist_residual_mps(
    params: GaitParams, strokes: LegStrokes, geometry: LegGeometry = DEFAULT_GEOMETRY
) -> float:
    """The largest foot-velocity error of the best-fitting rigid twist, m/s."""
    a, solver, b = _twist_equations(params, strokes, geometry)
    return float(np.max(np.abs(a @ (solver @ b) - b)))


def _twist_equations(
    params: GaitParams, strokes: LegStrokes, geometry: LegGeometry
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The equations' matrix ``(8, 3)``, its least-squares solver ``(3, 8)`` and the foot
    velocities ``(8,)`` of the strokes."""
    cx = ((strokes.xs_mm + strokes.xg_mm) / 2.0).tolist()
    cy = ((strokes.ys_mm + strokes.yg_mm) / 2.0).tolist()
    a, solver = _twist_design(tuple(cx), tuple(cy), float(params.zn_mm), geometry)
    s = stroke_time_s(params) * 1000.0
    b = np.empty(8)
    b[0::2] = (strokes.xg_mm - strokes.xs_mm) / s
    b[1::2] = (strokes.yg_mm - strokes.ys_mm) / s
    return a, solver, b


@lru_cache(maxsize=64)
def _twist_design(
    cx_mm: Tuple[float, ...], cy_mm: Tuple[float, ...], zn_mm: float, geometry: LegGeometry
) -> Tuple[np.ndarray, np.ndarray]:
    """The ``(8, 3)`` equations' matrix of strokes centred at ``(cx, cy)`` (leg frame, mm)
    at stance ``zn_mm`` and its pseudo-inverse, the least-squares solver (full column rank:
    the legs are apart): the same for every stroke of a gait centred where it centres
    them (read-only, shared)."""
    centres_mm = np.stack([np.array(cx_mm), np.array(cy_mm), np.full(4, zn_mm)], axis=-1)
    r = leg_frame_to_body(centres_mm, None, geometry)[:, :2]
    a = np.zeros((8, 3))
    a[0::2, 0] = 1.0
    a[0::2, 2] = -r[:, 1]
    a[1::2, 1] = 1.0
    a[1::2, 2] = r[:, 0]
    solver = np.linalg.pinv(a)
    for array in (a, solver):
        array.setflags(write=False)
    return a, solver
