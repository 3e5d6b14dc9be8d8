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

1. *Boundary*: the whole change from the previous half cycle's gait is scaled (by a share
   in :data:`CHANGE_SHARES`, then limited as below) to the largest whose joints, from the
   last sample of the previous half cycle to the first of this one, turn at most
   :data:`BOUNDARY_SHARE` of what the servos follow between two samples (nominal
   geometry). Share 0 keeps the previous gait, whose own cycle is within the cap of step 3,
   so a safe share always exists; a change the boundary allows is taken at once.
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

import bisect
import functools
import math
from typing import List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.errors import ParameterError
from dogzilla_gait.policies.gait import (
    GaitParams,
    LegStrokes,
    StepProfile,
    profile_targets,
    step_profile,
)
from dogzilla_gait.policies.kinematics import LEG_NAMES, joint_angles_all, leg_frame_to_body
from dogzilla_gait.policies.servo_speed import joint_step_limit_rad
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
# The joint step across a half-cycle boundary, as a share of the servo limit: below deploy's
# CHANGE_MARGIN (0.95), whose stream check at the limit itself must never be what stops a run.
BOUNDARY_SHARE = 0.9
CHANGE_SHARES: Tuple[float, ...] = (1.0, 0.875, 0.75, 0.625, 0.5, 0.375, 0.25, 0.125)
_STEP_LIMIT_RAD = float(joint_step_limit_rad(SAMPLE_PERIOD_S))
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
    return _base_gait(float(zm_mm))


@functools.lru_cache(maxsize=16)
def _base_gait(zm_mm: float) -> GaitParams:
    """:func:`base_gait`, made (and checked) once per step height: a half cycle asks for
    its gait several times, and the parameters are frozen."""
    return GaitParams(
        xs_mm=0.0,
        xg_mm=0.0,
        zn_mm=ZN_MM,
        zm_mm=zm_mm,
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
    return foot_ground_velocity(command, _stroke_centres_m()) * (BETA * PERIOD_S * 1000.0)


@functools.lru_cache(maxsize=1)
def _stroke_centres_m() -> np.ndarray:
    """Every leg's stroke centre of the gait, body frame, ``(4, 2)`` m (read-only)."""
    centres = stroke_centres_body_m(base_gait())
    centres.setflags(write=False)
    return centres


def zm_cap_mm(strokes_mm: np.ndarray) -> np.ndarray:
    """The step height cap (bilinear in :data:`ZM_CAP_MM`) of strokes ``(..., 2)``, mm."""
    s = np.asarray(strokes_mm, dtype=float)
    caps = [_cap_mm(dx, dy) for dx, dy in s.reshape(-1, 2).tolist()]
    return np.array(caps).reshape(s.shape[:-1])


def stroke_x_limit_mm(dy_mm: np.ndarray) -> np.ndarray:
    """The largest ``|dx|`` (mm) whose step height cap at ``|dy|`` is still ZM_MIN_MM.

    Along x at a fixed ``|dy|`` the cap is piecewise linear and falls; the limit is where
    it crosses ZM_MIN_MM (vectorised over ``dy_mm``).
    """
    dy = np.asarray(dy_mm, dtype=float)
    return np.array([_x_limit_mm(v) for v in dy.reshape(-1).tolist()]).reshape(dy.shape)


# The cap table as plain floats: the gait runs on four legs, where numpy's per-call cost
# would be most of the price (the robot computes every half cycle's gait too).
_CAP_DX: Tuple[float, ...] = tuple(CAP_DX_MM.tolist())
_CAP_DY: Tuple[float, ...] = tuple(CAP_DY_MM.tolist())
_CAP_ROWS: Tuple[Tuple[float, ...], ...] = tuple(tuple(row) for row in ZM_CAP_MM.tolist())


def _cell(nodes: Tuple[float, ...], value: float) -> Tuple[int, float]:
    """The table interval ``value`` falls in (the end ones beyond the nodes) and its
    linear weight there."""
    i = min(max(bisect.bisect_right(nodes, value) - 1, 0), len(nodes) - 2)
    return i, (value - nodes[i]) / (nodes[i + 1] - nodes[i])


def _cap_mm(dx_mm: float, dy_mm: float) -> float:
    """:func:`zm_cap_mm` of one stroke, mm."""
    i, u = _cell(_CAP_DX, min(abs(dx_mm), _CAP_DX[-1]))
    j, v = _cell(_CAP_DY, min(abs(dy_mm), _CAP_DY[-1]))
    z0, z1 = _CAP_ROWS[i], _CAP_ROWS[i + 1]
    return (
        z0[j] * (1 - u) * (1 - v)
        + z1[j] * u * (1 - v)
        + z0[j + 1] * (1 - u) * v
        + z1[j + 1] * u * v
    )


def _x_limit_mm(dy_mm: float) -> float:
    """:func:`stroke_x_limit_mm` of one ``dy``, mm."""
    # The cap at the dx nodes: there the bilinear weights in x are 0 and 1, so it is the
    # table's columns interpolated in y alone (what zm_cap_mm gives at those points).
    j, v = _cell(_CAP_DY, min(abs(dy_mm), _CAP_DY[-1]))
    column = [row[j] * (1 - v) + row[j + 1] * v for row in _CAP_ROWS]
    last = max(sum(c >= ZM_MIN_MM for c in column) - 1, 0)  # the last node at or above
    nxt = min(last + 1, len(column) - 1)
    c0, c1 = column[last], column[nxt]
    fall = (c0 - ZM_MIN_MM) / (c0 - c1) if c0 > c1 else 0.0
    x0, x1 = _CAP_DX[last], _CAP_DX[nxt]
    return x0 + min(max(fall, 0.0), 1.0) * (x1 - x0)


def safe_gait(strokes_mm: np.ndarray, zm_mm: float) -> HalfGait:
    """``strokes_mm`` ``(4, 2)`` and ``zm_mm`` limited as the module doc's steps 2 and 3."""
    return _limited(np.asarray(strokes_mm, dtype=float).reshape(4, 2).tolist(), zm_mm)


def _limited(strokes_mm: Sequence[Sequence[float]], zm_mm: float) -> HalfGait:
    """:func:`safe_gait` of four ``(dx, dy)`` pairs in plain floats."""
    legs = []
    for dx, dy in strokes_mm:
        dy = min(max(dy, -DY_MAX_MM), DY_MAX_MM)
        limit = _x_limit_mm(dy)
        legs.append((min(max(dx, -limit), limit), dy))
    cap = min(_cap_mm(dx, dy) for dx, dy in legs)
    return HalfGait(np.array(legs), float(min(max(zm_mm, ZM_MIN_MM), max(cap, ZM_MIN_MM))))


def half_cycle_gait(
    command: Twist,
    action: np.ndarray,
    previous: Optional[HalfGait] = None,
    half_index: Optional[int] = None,
) -> HalfGait:
    """The gait of the half cycle about to run (module doc): the command's nominal strokes
    plus the action's corrections, limited, and scaled from ``previous`` into what the
    servos follow across the boundary.

    Args:
        command: the body twist (vx, vy m/s, wz rad/s).
        action: the policy's action in [-1, 1]^9 (:data:`ACTION_NAMES`; clipped).
        previous: the gait of the half cycle that ran last (None: the first half cycle,
            taken as asked: the start from standing is deploy's ramp, not a change).
        half_index: the index of the half cycle about to run (where its boundary falls in
            the sample schedule; needed with ``previous``).

    Raises:
        ParameterError: ``previous`` without ``half_index``.
    """
    # four legs: plain floats from here (numpy's per-call cost would be most of the price)
    values = action_values(action).tolist()
    nominal = nominal_strokes_mm(command).tolist()
    target = [(x + dx, y + dy) for (x, y), dx, dy in zip(nominal, values[0:4], values[4:8])]
    asked = _limited(target, values[8])
    if previous is None:
        return asked
    if half_index is None or half_index < 1:
        raise ParameterError(
            f"a change from a previous half gait needs the half cycle's index >= 1, "
            f"got {half_index}",
            "pass half_index, the index of the half cycle about to run",
        )
    return _boundary_safe(previous, target, values[8], asked, int(half_index))


def _boundary_safe(
    previous: HalfGait,
    target: Sequence[Tuple[float, float]],
    zm_mm: float,
    asked: HalfGait,
    half_index: int,
) -> HalfGait:
    """The largest share of the change from ``previous`` to ``target`` (the asked gait
    first, alone: the common case) whose joint step across half cycle ``half_index``'s
    boundary is within :data:`BOUNDARY_SHARE` of the limit; ``previous`` itself when none
    is."""
    first = int(half_cycle_ticks(half_index)[0])
    if _boundary_steps_safe(previous, [asked], first)[0]:
        return asked
    before = previous.strokes_mm.tolist()
    candidates = []
    for share in CHANGE_SHARES[1:]:
        strokes = [
            (x0 + share * (x - x0), y0 + share * (y - y0))
            for (x, y), (x0, y0) in zip(target, before)
        ]
        candidates.append(_limited(strokes, previous.zm_mm + share * (zm_mm - previous.zm_mm)))
    safe = _boundary_steps_safe(previous, candidates, first)
    return candidates[int(np.argmax(safe))] if safe.any() else previous


def _boundary_steps_safe(
    previous: HalfGait, candidates: Sequence[HalfGait], first_tick: int
) -> np.ndarray:
    """For each candidate, whether every joint, from ``previous``'s last sample before
    ``first_tick`` to the candidate's first, turns at most :data:`BOUNDARY_SHARE` of the
    servo limit (nominal geometry)."""
    # the foot at one tick is linear in the strokes and the step height (thesis eqs. 29-31)
    (p_end, p_start), (l_end, l_start) = _boundary_profile(first_tick)
    n = len(candidates)
    strokes = np.array([previous.strokes_mm] + [c.strokes_mm for c in candidates])
    zm = np.array([previous.zm_mm] + [c.zm_mm for c in candidates])
    progress = np.concatenate([p_end[None], np.broadcast_to(p_start, (n, 4))])
    lift = np.concatenate([l_end[None], np.broadcast_to(l_start, (n, 4))])
    feet = np.empty((n + 1, 4, 3))
    feet[..., :2] = strokes * (progress - 0.5)[..., None]
    feet[..., 2] = ZN_MM - zm[:, None] * lift
    joints, reachable = joint_angles_all(leg_frame_to_body(feet), return_mask=True)
    step = np.abs(joints[1:] - joints[0]).reshape(n, -1).max(axis=1)
    return reachable[1:].all(axis=1) & (step <= BOUNDARY_SHARE * _STEP_LIMIT_RAD)


@functools.lru_cache(maxsize=8)
def _boundary_profile(first_tick: int) -> Tuple[Tuple[np.ndarray, np.ndarray], ...]:
    """The step profile's ``progress`` and ``lift`` ``(4,)`` at the last sample before the
    boundary at ``first_tick`` and at the first after it (the timing repeats every cycle)."""
    per_cycle = int(round(PERIOD_S / SAMPLE_PERIOD_S))
    tick = first_tick % per_cycle + per_cycle
    profile = _half_cycle_profile((tick - 1, tick), SAMPLE_PERIOD_S)
    return (profile.progress[0], profile.progress[1]), (profile.lift[0], profile.lift[1])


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
    and the planned support ``(n, 4)``, read-only (thesis eqs. 29-31 per leg; the step
    profile of each set of ticks is computed once)."""
    profile = _half_cycle_profile(tuple(np.asarray(ticks).tolist()), float(tick_s))
    return profile_targets(gait.params, profile, gait.leg_strokes)


@functools.lru_cache(maxsize=64)
def _half_cycle_profile(ticks: Tuple[int, ...], tick_s: float) -> StepProfile:
    """The step profile of the fixed timing at ``ticks`` (the same for every half gait:
    their timing is one; read-only, shared)."""
    profile = step_profile(base_gait(), np.asarray(ticks, dtype=float) * tick_s)
    for array in profile:
        array.setflags(write=False)
    return profile
