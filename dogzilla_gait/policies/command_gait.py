"""The command policy's gait, half a cycle at a time: (command, action) in, a checked gait out.

``DogzillaCommand-v0`` and the robot compute every half cycle's gait with the same pure
function, :func:`half_cycle_gait`, so what the robot streams is what the env simulated.

The gait is the steering gaits' trot (``configs/steer.yaml``): period :data:`PERIOD_S`,
duty factor :data:`BETA`, the half ellipse, strokes centred under the hips at stance
height :data:`ZN_MM`. Its timing is fixed: a change of the duty factor at a half-cycle
boundary would move the supporting feet along the ground (a foot's place in its support
depends on beta), and a change of period would leave the half cycles a fractional number
of samples apart; so the action sets strokes and step height only.

Each leg's stroke (touch-down minus lift-off, leg frame, mm) is the nominal stroke of the
command, ``(v + w x r) * beta * T`` (thesis eq. 13, module
:mod:`~dogzilla_gait.policies.steer`), plus the action's bounded correction. Three steps
then make it safe by construction:

1. *Slew*: from the previous half cycle's gait the whole change is scaled so that no
   stroke component moves more than :data:`STROKE_SLEW_MM` and the step height no more
   than :data:`ZM_SLEW_MM` (a foot at a boundary then jumps at most half a stroke's
   change): every half-cycle change stays inside what the servos follow.
2. *Stroke limit*: ``|dy| <= DY_MAX_MM`` and ``|dx|`` at most where the step height cap
   below still allows :data:`ZM_MIN_MM` (:func:`stroke_x_limit_mm`). The command box's
   corners ask more (vx 0.3 m/s with wz 1.5 rad/s wants a 69 mm stroke): there the stroke
   is clipped, and the walked twist falls short of the command.
3. *Step height cap*: ``zm <= min over legs of ZM_CAP_MM(|dx|, |dy|)`` (bilinear), the
   largest step height whose cycle turns no joint more than 0.83 of what the servos follow
   between two samples :data:`SAMPLE_PERIOD_S` apart (a bisection on
   :func:`~dogzilla_gait.policies.servo_speed.max_cycle_joint_step_rad` at every node, for
   the nominal geometry; 0.02 below the steering tables' SERVO_HEADROOM of 0.85 to cover the
   interpolation). Every leg's joint steps depend on its own stroke and the shared step
   height only, so the cap of each leg bounds the whole gait.

The strokes stay inside LEG_LIMIT (``|dx| / 2 <= 31 mm``, ``|dy| / 2 <= 17 mm``).
"""

from __future__ import annotations

import math
from typing import List, NamedTuple, Optional, Tuple

import numpy as np

from dogzilla_gait.errors import ParameterError
from dogzilla_gait.policies.gait import GaitParams, LegStrokes, leg_frame_targets
from dogzilla_gait.policies.kinematics import LEG_NAMES
from dogzilla_gait.policies.steer import Twist, foot_ground_velocity, stroke_centres_body_m

PERIOD_S = 0.3
BETA = 0.6
ZN_MM = 105.0
SHAPE = "ellipse"
PHASE_ORDER = "trot"
SAMPLE_PERIOD_S = 0.02  # the step height caps hold for this sample period
HALF_S = PERIOD_S / 2.0

# The action's bounds: each leg's stroke correction (x, y) and the step height, mm.
DX_CORRECTION_MM = 16.0
DY_CORRECTION_MM = 12.0
ZM_RANGE_MM = (5.0, 16.0)
ZM_MIN_MM = ZM_RANGE_MM[0]
STROKE_SLEW_MM = 4.0
ZM_SLEW_MM = 2.0
DY_MAX_MM = 34.0

# ZM_CAP_MM[i, j]: the largest step height at |dx| = CAP_DX_MM[i], |dy| = CAP_DY_MM[j]
# (module doc, step 3), floored to 0.1 mm; 0 where no step height is safe.
CAP_DX_MM = np.array([0.0, 10.0, 20.0, 30.0, 40.0, 45.0, 50.0, 54.0, 58.0, 62.0, 66.0])
CAP_DY_MM = np.array([0.0, 8.0, 16.0, 24.0, 30.0, 34.0])
ZM_CAP_MM = np.array(
    [
        [15.3, 14.8, 14.3, 13.6, 13.0, 12.5],
        [15.2, 14.8, 14.2, 13.5, 12.9, 12.4],
        [15.0, 14.6, 14.0, 13.3, 12.7, 12.1],
        [14.7, 14.2, 13.6, 12.9, 12.1, 11.4],
        [14.2, 13.7, 13.1, 12.2, 11.3, 10.4],
        [13.9, 13.4, 12.8, 10.5, 8.5, 6.9],
        [12.9, 11.1, 8.9, 6.3, 4.1, 2.4],
        [9.7, 7.8, 5.5, 2.7, 0.3, 0.0],
        [6.5, 4.4, 1.9, 0.0, 0.0, 0.0],
        [3.1, 0.9, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ]
)
for _table in (CAP_DX_MM, CAP_DY_MM, ZM_CAP_MM):
    _table.setflags(write=False)

ACTION_NAMES: Tuple[str, ...] = (
    tuple(f"{leg}_dx_mm" for leg in LEG_NAMES)
    + tuple(f"{leg}_dy_mm" for leg in LEG_NAMES)
    + ("zm_mm",)
)
ACTION_SIZE = len(ACTION_NAMES)
ACTION_LOW = np.array([-DX_CORRECTION_MM] * 4 + [-DY_CORRECTION_MM] * 4 + [ZM_RANGE_MM[0]])
ACTION_HIGH = np.array([DX_CORRECTION_MM] * 4 + [DY_CORRECTION_MM] * 4 + [ZM_RANGE_MM[1]])


class HalfGait(NamedTuple):
    """One half cycle's gait: every leg's stroke and the step height.

    Attributes:
        strokes_mm: ``(4, 2)`` touch-down minus lift-off (x, y) per leg, LEGS order, mm.
        zm_mm: step height, mm.
    """

    strokes_mm: np.ndarray
    zm_mm: float

    @property
    def params(self) -> GaitParams:
        """The gait's parameters (the strokes are per leg: :attr:`leg_strokes`)."""
        return base_gait(self.zm_mm)

    @property
    def leg_strokes(self) -> LegStrokes:
        """The strokes as lift-off and touch-down ends, centred under the hips, mm."""
        half = self.strokes_mm / 2.0
        return LegStrokes(-half[:, 0], half[:, 0], -half[:, 1], half[:, 1])


def base_gait(zm_mm: float = 15.0) -> GaitParams:
    """The fixed-timing trot every half cycle runs (module doc), at step height ``zm_mm``."""
    return GaitParams(
        xs_mm=0.0,
        xg_mm=0.0,
        zn_mm=ZN_MM,
        zm_mm=float(zm_mm),
        beta=BETA,
        period_s=PERIOD_S,
        shape=SHAPE,
        phase_order=PHASE_ORDER,
    )


def action_layout() -> List[Tuple[str, float, float]]:
    """``(name, low, high)`` of every action component (a in [-1, 1] maps linearly)."""
    return [
        (name, float(lo), float(hi)) for name, lo, hi in zip(ACTION_NAMES, ACTION_LOW, ACTION_HIGH)
    ]


def action_values(action: np.ndarray) -> np.ndarray:
    """The physical values (mm) of an action in [-1, 1]^9 (clipped into the box first)."""
    a = np.minimum(np.maximum(np.asarray(action, dtype=float).reshape(-1), -1.0), 1.0)
    if a.shape != (ACTION_SIZE,):
        raise ParameterError(
            f"a command action has {ACTION_SIZE} entries, got {a.shape[0]}",
            f"give {', '.join(ACTION_NAMES)}",
        )
    return ACTION_LOW + (a + 1.0) * 0.5 * (ACTION_HIGH - ACTION_LOW)


def nominal_strokes_mm(command: Twist) -> np.ndarray:
    """Every leg's stroke for ``command`` at gain 1, ``(v + w x r) * beta * T``, ``(4, 2)`` mm.

    Not checked against LEG_LIMIT: :func:`half_cycle_gait` limits what it runs.
    """
    centres = stroke_centres_body_m(base_gait())
    return foot_ground_velocity(command, centres) * (BETA * PERIOD_S * 1000.0)


def zm_cap_mm(strokes_mm: np.ndarray) -> np.ndarray:
    """The step height cap (bilinear in :data:`ZM_CAP_MM`) of strokes ``(..., 2)``, mm."""
    s = np.abs(np.asarray(strokes_mm, dtype=float))
    x = np.minimum(s[..., 0], CAP_DX_MM[-1])
    y = np.minimum(s[..., 1], CAP_DY_MM[-1])
    i = np.clip(np.searchsorted(CAP_DX_MM, x, side="right") - 1, 0, len(CAP_DX_MM) - 2)
    j = np.clip(np.searchsorted(CAP_DY_MM, y, side="right") - 1, 0, len(CAP_DY_MM) - 2)
    u = (x - CAP_DX_MM[i]) / (CAP_DX_MM[i + 1] - CAP_DX_MM[i])
    v = (y - CAP_DY_MM[j]) / (CAP_DY_MM[j + 1] - CAP_DY_MM[j])
    z = ZM_CAP_MM
    return (
        z[i, j] * (1 - u) * (1 - v)
        + z[i + 1, j] * u * (1 - v)
        + z[i, j + 1] * (1 - u) * v
        + z[i + 1, j + 1] * u * v
    )


def stroke_x_limit_mm(dy_mm: np.ndarray) -> np.ndarray:
    """The largest ``|dx|`` (mm) whose step height cap at ``|dy|`` is still ZM_MIN_MM.

    Along x at a fixed ``|dy|`` the cap is piecewise linear and falls; the limit is where
    it crosses ZM_MIN_MM (vectorised over ``dy_mm``).
    """
    shape = np.shape(dy_mm)
    y = np.minimum(np.abs(np.asarray(dy_mm, dtype=float)), CAP_DY_MM[-1]).reshape(-1)
    # The cap at the dx nodes: there the bilinear weights in x are 0 and 1, so it is the
    # table's columns interpolated in y alone (what zm_cap_mm gives at those points).
    j = np.clip(np.searchsorted(CAP_DY_MM, y, side="right") - 1, 0, len(CAP_DY_MM) - 2)
    v = (y - CAP_DY_MM[j]) / (CAP_DY_MM[j + 1] - CAP_DY_MM[j])
    column = ZM_CAP_MM[:, j] * (1 - v) + ZM_CAP_MM[:, j + 1] * v  # (n_dx, n)
    above = column >= ZM_MIN_MM  # (n_dx, ...): True up to the crossing
    last = np.maximum(np.sum(above, axis=0) - 1, 0)  # the last node at or above the floor
    nxt = np.minimum(last + 1, len(CAP_DX_MM) - 1)
    take = np.take_along_axis
    c0, c1 = take(column, last[None], 0)[0], take(column, nxt[None], 0)[0]
    x0, x1 = CAP_DX_MM[last], CAP_DX_MM[nxt]
    fall = np.where(c0 > c1, (c0 - ZM_MIN_MM) / np.where(c0 > c1, c0 - c1, 1.0), 0.0)
    return (x0 + np.clip(fall, 0.0, 1.0) * (x1 - x0)).reshape(shape)


def safe_gait(strokes_mm: np.ndarray, zm_mm: float) -> HalfGait:
    """``strokes_mm`` ``(4, 2)`` and ``zm_mm`` limited as the module doc's steps 2 and 3."""
    s = np.array(strokes_mm, dtype=float).reshape(4, 2)
    s[:, 1] = np.clip(s[:, 1], -DY_MAX_MM, DY_MAX_MM)
    limit = stroke_x_limit_mm(s[:, 1])
    s[:, 0] = np.clip(s[:, 0], -limit, limit)
    cap = float(np.min(zm_cap_mm(s)))
    return HalfGait(s, float(min(max(zm_mm, ZM_MIN_MM), max(cap, ZM_MIN_MM))))


def half_cycle_gait(
    command: Twist, action: np.ndarray, previous: Optional[HalfGait] = None
) -> HalfGait:
    """The gait of the half cycle about to run (module doc): the command's nominal strokes
    plus the action's corrections, slewed from ``previous`` and limited.

    Args:
        command: the body twist (vx, vy m/s, wz rad/s).
        action: the policy's action in [-1, 1]^9 (:data:`ACTION_NAMES`; clipped).
        previous: the gait of the half cycle that ran last (None: the first half cycle,
            taken as asked: the start from standing is deploy's ramp, not a change).
    """
    values = action_values(action)
    target = nominal_strokes_mm(command) + np.stack([values[0:4], values[4:8]], axis=-1)
    zm = float(values[8])
    if previous is not None:
        target, zm = _slewed(previous, target, zm)
    return safe_gait(target, zm)


def _slewed(previous: HalfGait, strokes_mm: np.ndarray, zm_mm: float) -> Tuple[np.ndarray, float]:
    """The step from ``previous`` to the target, scaled as a whole into the slew limits."""
    d_stroke = strokes_mm - previous.strokes_mm
    d_zm = zm_mm - previous.zm_mm
    worst = max(float(np.max(np.abs(d_stroke))) / STROKE_SLEW_MM, abs(d_zm) / ZM_SLEW_MM)
    scale = 1.0 / worst if worst > 1.0 else 1.0
    return previous.strokes_mm + scale * d_stroke, previous.zm_mm + scale * d_zm


def row_action(command: Twist, row: dict) -> np.ndarray:
    """The action whose gait is a steering-table row's for ``command`` (nearest in-bounds).

    The row's strokes are the command scaled by its gains (``gain_vx``, ``gain_vy``,
    ``gain_wz``), the correction is their difference to the nominal strokes, clipped into
    the action's bounds; its ``zm_mm`` likewise.

    Raises:
        ParameterError: the row's timing or stroke centre is not this gait's (module doc).
    """
    fixed = {"beta": BETA, "period_s": PERIOD_S, "zn_mm": ZN_MM, "x_centre_mm": 0.0}
    fixed["y_centre_mm"] = 0.0
    for key, value in fixed.items():
        if key in row and not math.isclose(float(row[key]), value, abs_tol=1e-9):
            raise ParameterError(
                f"the row's {key} = {row[key]:g} is not the command gait's {value:g}",
                "use a steering table of the command gait's timing (configs/steer.yaml)",
            )
    scaled = Twist(
        command.vx_mps * float(row["gain_vx"]),
        command.vy_mps * float(row["gain_vy"]),
        command.wz_radps * float(row["gain_wz"]),
    )
    correction = nominal_strokes_mm(scaled) - nominal_strokes_mm(command)
    values = np.concatenate([correction[:, 0], correction[:, 1], [float(row["zm_mm"])]])
    a = 2.0 * (values - ACTION_LOW) / (ACTION_HIGH - ACTION_LOW) - 1.0
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def half_cycle_ticks(half_index: int, tick_s: float = SAMPLE_PERIOD_S) -> np.ndarray:
    """The sample ticks ``k`` (at ``k * tick_s`` from the gait's start) of half cycle
    ``half_index``: those with ``k * tick_s`` in ``[h T/2, (h + 1) T/2)``.

    At T = 0.3 s and 20 ms the halves hold 8 and 7 samples in turn: the stream keeps its
    fixed schedule and the phase stays locked to it.
    """
    per_half = HALF_S / float(tick_s)
    first = int(math.ceil(half_index * per_half - 1e-9))
    end = int(math.ceil((half_index + 1) * per_half - 1e-9))
    return np.arange(first, end)


def half_cycle_feet(gait: HalfGait, ticks: np.ndarray, tick_s: float = SAMPLE_PERIOD_S):
    """The foot targets of ``gait`` at ``ticks``: ``(n, 4, 3)`` mm, leg frame (z down),
    and the planned support ``(n, 4)`` (thesis eqs. 29-31 per leg)."""
    times = np.asarray(ticks, dtype=float) * float(tick_s)
    return leg_frame_targets(gait.params, times, gait.leg_strokes)
