"""How far a servo can turn between two streamed targets, and how far a gait asks it to.

One definition for deploy (which refuses a stream the servos cannot follow,
:func:`dogzilla_gait.deploy.wire.frames.continuity_violations`) and for the search (which
must only hand out gaits deploy will send).

Derivation. A position servo turns towards its target at most at its speed, 0.1 s per
60 deg (Yahboom "About servo", shared/reference/dogzilla-s1.md), so
``omega = (pi / 3) / 0.1 s = 10.47 rad/s``. Between two targets sent ``dt`` apart a
joint covers at most ``omega * dt`` (0.209 rad = 12.0 deg at 20 ms, 20.4 deg at the
thesis' 34 ms).
"""

from __future__ import annotations

import math
from typing import Optional, Union

import numpy as np

from dogzilla_gait.policies.gait import GaitParams, LegStrokes, leg_frame_targets
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    LegGeometry,
    joint_angles_all,
    leg_frame_to_body,
)

SERVO_TIME_PER_60_DEG_S = 0.1
SERVO_SPEED_RAD_S = math.radians(60.0) / SERVO_TIME_PER_60_DEG_S  # 10.47 rad/s
# A replay samples the gait at t = k dt while the cycle is rarely a whole number of dt,
# so successive cycles meet the gait at other phases: the step is measured from this
# many start phases per sample period, the worst one counts.
PHASES_PER_SAMPLE = 8


def joint_step_limit_rad(
    sample_period_s: Union[float, np.ndarray], speed_rad_s: float = SERVO_SPEED_RAD_S
) -> np.ndarray:
    """The largest joint turn the servos follow between two targets ``sample_period_s``
    apart, rad (``omega * dt``, module doc; vectorised over periods)."""
    return float(speed_rad_s) * np.asarray(sample_period_s, dtype=float)


def joint_steps(joints_rad: np.ndarray) -> np.ndarray:
    """|q[k+1] - q[k]| of a joint trajectory ``(N, 4, 3)`` (rad): ``(N - 1, 4, 3)``."""
    return np.abs(np.diff(np.asarray(joints_rad, dtype=float), axis=0))


def max_cycle_joint_step_rad(
    params: GaitParams,
    sample_period_s: float,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
    strokes: Optional[LegStrokes] = None,
) -> float:
    """The largest turn of any joint between two targets ``sample_period_s`` apart, at any
    phase of the gait's cycle, rad.

    The foot targets (thesis eqs. 29-31) at ``t`` and ``t + dt`` for
    :data:`PHASES_PER_SAMPLE` start times per sample period over one cycle, through the
    closed-form IK (thesis eq. 12) of ``geometry``; inf when a target is out of reach.
    """
    dt = float(sample_period_s)
    n = max(1, int(math.ceil(params.period_s / dt * PHASES_PER_SAMPLE)))
    t0 = np.arange(n) * (params.period_s / n)
    feet_mm, _ = leg_frame_targets(params, np.stack([t0, t0 + dt]), strokes)
    q, reachable = joint_angles_all(
        leg_frame_to_body(feet_mm, None, geometry), geometry=geometry, return_mask=True
    )
    if not np.all(reachable):
        return math.inf
    return float(joint_steps(q).max())


def joint_step_excess(
    params: GaitParams,
    sample_period_s: float,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
    strokes: Optional[LegStrokes] = None,
) -> float:
    """How far the gait's largest joint step is above :func:`joint_step_limit_rad`, / limit.

    0 when deploy can stream the gait at ``sample_period_s``; 1 means twice the turn the
    servos can follow (inf when a target is out of reach).
    """
    limit = float(joint_step_limit_rad(sample_period_s))
    step = max_cycle_joint_step_rad(params, sample_period_s, geometry, strokes)
    return max(step / limit - 1.0, 0.0)
