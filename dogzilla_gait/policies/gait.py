"""The step-function gait (thesis §6-9): parameters, event timing, foot and joint trajectories.

All trajectories are computed for whole arrays of sample times at once (no Python loop over
samples) and are periodic, so a replay can ask for any time span.

Coordinates: foot targets come in the vendor leg frame (mm, origin at the thigh joint,
x forward, y left, z down; see :mod:`dogzilla_gait.policies.kinematics`) or, through
:func:`foot_trajectory`, in the body frame (m, z up).

Sign convention of the parameters: ``zn_mm`` is the stance height, the foot's depth below
the thigh joint while it supports the body (the vendor's z, 75-115 mm); ``zm_mm`` > 0 is
how far the foot lifts during transfer. The thesis writes the same lift as Zm = -0.015 m
because its z axis points down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Dict, Mapping, NamedTuple, Optional, Tuple

import numpy as np

from dogzilla_gait.errors import ParameterError
from dogzilla_gait.policies import gait_theory as theory
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    LEG_LIMIT_MM,
    LegGeometry,
    joint_angles_all,
    leg_frame_to_body,
)

GAITS: Tuple[str, ...] = ("continuous", "discontinuous")
SHAPES: Tuple[str, ...] = ("rectangle", "ellipse")
# Which legs move together: "walk" is the thesis' wave gait order (eqs. 24-27, one leg at
# a time); "trot" moves the diagonal pairs FL+RR and FR+RL half a cycle apart.
PHASE_ORDERS: Tuple[str, ...] = ("walk", "trot")

# A cycle must be streamed as at least this many foot targets, or the step function
# (lift, carry, place: eqs. 29-31) degenerates into a few jumps.
MIN_SAMPLES_PER_CYCLE = 8
# The shortest sample period the gait is streamed at (deploy over the 115200 baud link,
# and the env's default control period), s.
FASTEST_SAMPLE_PERIOD_S = 0.020


def min_period_s(sample_period_s: float) -> float:
    """The shortest cycle period that still gives MIN_SAMPLES_PER_CYCLE samples, s."""
    return MIN_SAMPLES_PER_CYCLE * float(sample_period_s)


# Allowed range of every numeric field: (low, high, unit). Foot coordinates are the
# vendor LEG_LIMIT. The period range is wider than the firmware's own gait (PERIOD
# 1.5-8 s) because streamed foot targets are limited by servo speed, not by that setting;
# its low end is MIN_SAMPLES_PER_CYCLE samples of the fastest sample period (a given
# sample period may need more: check_samples_per_cycle).
PARAM_RANGES: Dict[str, Tuple[float, float, str]] = {
    "xs_mm": (float(LEG_LIMIT_MM[0, 0]), float(LEG_LIMIT_MM[0, 1]), "mm"),
    "xg_mm": (float(LEG_LIMIT_MM[0, 0]), float(LEG_LIMIT_MM[0, 1]), "mm"),
    "ys_mm": (float(LEG_LIMIT_MM[1, 0]), float(LEG_LIMIT_MM[1, 1]), "mm"),
    "yg_mm": (float(LEG_LIMIT_MM[1, 0]), float(LEG_LIMIT_MM[1, 1]), "mm"),
    "zn_mm": (float(LEG_LIMIT_MM[2, 0]), float(LEG_LIMIT_MM[2, 1]), "mm"),
    "zm_mm": (0.0, float(LEG_LIMIT_MM[2, 1] - LEG_LIMIT_MM[2, 0]), "mm"),
    "beta": (0.5, 0.95, ""),
    "period_s": (min_period_s(FASTEST_SAMPLE_PERIOD_S), 8.0, "s"),
}
# The discontinuous gait needs time for its two body-propulsion phases: 4(1 - β) < 1.
DISCONTINUOUS_MIN_BETA = 0.76


@dataclass(frozen=True)
class GaitParams:
    """One set of step-function parameters (thesis eqs. 29-31) and the gait timing.

    Attributes:
        xs_mm: foot x where a transfer starts (lift-off, the rear end of the stroke), mm.
        xg_mm: foot x where a transfer ends (touch-down, the front end), mm.
        ys_mm: foot y at lift-off, mm (0 for straight walking).
        yg_mm: foot y at touch-down, mm.
        zn_mm: stance height, foot depth below the thigh joint on the ground, mm.
        zm_mm: step height, how far the foot lifts during transfer, mm (> 0 is up).
        beta: duty factor β, the fraction of the cycle each foot is on the ground.
        period_s: cycle period T, s.
        gait: ``"continuous"`` (body moves steadily) or ``"discontinuous"`` (two-phase wave
            gait: the body moves only while all four feet are down, eqs. 17-18).
        shape: transfer path, ``"rectangle"`` (eqs. 29-31) or ``"ellipse"`` (the thesis'
            Webots version).
        phase_order: ``"walk"`` (the thesis' wave gait phases, eqs. 24-27) or ``"trot"``
            (diagonal pairs FL+RR, FR+RL half a cycle apart; continuous gait only).

    Raises:
        ParameterError: a field is outside its range; the message names it.
    """

    xs_mm: float = -20.0
    xg_mm: float = 20.0
    ys_mm: float = 0.0
    yg_mm: float = 0.0
    zn_mm: float = 105.0
    zm_mm: float = 15.0
    beta: float = 0.75
    period_s: float = 1.0
    gait: str = "continuous"
    shape: str = "rectangle"
    phase_order: str = "walk"

    def __post_init__(self) -> None:
        for name, (lo, hi, unit) in PARAM_RANGES.items():
            value = getattr(self, name)
            # (a plain float, what every caller passes, skips the two isinstance checks)
            if type(value) is not float and (
                isinstance(value, bool) or not isinstance(value, (int, float, np.floating))
            ):
                raise ParameterError(
                    f"{name} must be a number, got {value!r}", f"give {name} in {unit or 'units'}"
                )
            if not math.isfinite(value) or not lo <= value <= hi:
                raise ParameterError(
                    f"{name} = {value} is outside its range [{lo:g}, {hi:g}] {unit}".strip(),
                    f"choose {name} between {lo:g} and {hi:g}",
                )
        lowest = LEG_LIMIT_MM[2, 0]
        if self.zn_mm - self.zm_mm < lowest - 1e-9:
            raise ParameterError(
                f"zm_mm = {self.zm_mm} lifts the foot to z = {self.zn_mm - self.zm_mm:g} mm, "
                f"above the leg limit z >= {lowest:g} mm",
                f"with zn_mm = {self.zn_mm:g} keep zm_mm in [0, {self.zn_mm - lowest:g}]",
            )
        if self.gait not in GAITS:
            raise ParameterError(f"gait = {self.gait!r} is unknown", f"use one of {GAITS}")
        if self.shape not in SHAPES:
            raise ParameterError(f"shape = {self.shape!r} is unknown", f"use one of {SHAPES}")
        if self.phase_order not in PHASE_ORDERS:
            raise ParameterError(
                f"phase_order = {self.phase_order!r} is unknown", f"use one of {PHASE_ORDERS}"
            )
        if self.phase_order == "trot" and self.gait == "discontinuous":
            raise ParameterError(
                "phase_order = 'trot' needs the continuous gait",
                "use gait: continuous with a trot (the discontinuous gait moves one leg at a time)",
            )
        if self.gait == "discontinuous" and self.beta < DISCONTINUOUS_MIN_BETA:
            raise ParameterError(
                f"beta = {self.beta} is too small for the discontinuous gait",
                f"use beta in [{DISCONTINUOUS_MIN_BETA}, {PARAM_RANGES['beta'][1]}] "
                "(four transfers of (1 - beta)·T must leave time for the body to move)",
            )

    # --- derived quantities (never stored) -------------------------------------------
    @property
    def stroke_mm(self) -> float:
        """Stroke Rx: how far a supporting foot travels relative to the body, mm."""
        return abs(self.xg_mm - self.xs_mm)

    @property
    def direction(self) -> float:
        """+1 when the feet are placed forward (walking forward), -1 backward, 0 in place."""
        placed = self.xg_mm - self.xs_mm
        return float((placed > 0) - (placed < 0))  # np.sign in plain floats (every cycle)

    @property
    def stride_m(self) -> float:
        """Stride λ, the distance the body travels per cycle, m.

        Continuous gait: λ = Rx / β (thesis eq. 13). Discontinuous gait: the body moves
        Rx per cycle (eq. 23's v_D = Rx / T_D). Eq. 13 holds for the trot as for the walk:
        it only assumes that every foot supports for β·T while the body moves one stroke.
        """
        stroke_m = self.stroke_mm / 1000.0
        if self.gait == "discontinuous":
            return stroke_m
        return float(theory.stride_length(stroke_m, self.beta))

    @property
    def transfer_time_s(self) -> float:
        """Time Tm a foot spends in the air per cycle, (1 - β)·T, s."""
        return (1.0 - self.beta) * self.period_s

    @property
    def kinematic_speed_mps(self) -> float:
        """Body speed the feet command, signed stride over period (eqs. 13, 22-23), m/s."""
        return self.direction * self.stride_m / self.period_s

    @property
    def theoretical_lsm_m(self) -> float:
        """Longitudinal stability margin of the ideal gait: eq. 14 or eq. 16, m.

        The thesis has no margin for the trot; :func:`gait_theory.lsm_trot` computes it
        (the worst moment on two diagonal feet, never positive) with the centre of mass
        at the centre of the hips, as eq. 14 assumes.
        """
        stroke_m = self.stroke_mm / 1000.0
        if self.phase_order == "trot":
            hip = leg_frame_to_body(np.zeros(3), "FL")  # FL leg-frame origin, body frame
            xs, xg, ys, yg = np.array([self.xs_mm, self.xg_mm, self.ys_mm, self.yg_mm]) / 1000.0
            return float(theory.lsm_trot(self.beta, xs, xg, ys, yg, hip[0], hip[1]))
        if self.gait == "discontinuous":
            return float(theory.lsm_discontinuous(stroke_m))
        return float(theory.lsm_continuous(self.beta, stroke_m))

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def from_foot_speeds(cls, vx_mps: float, vz_mps: float, **kwargs: Any) -> GaitParams:
        """Parameters whose period follows from the transfer foot speeds.

        Continuous gait: T = t_t / (1 - β) (thesis eqs. 19-20). Discontinuous gait:
        T_D of eq. 18, and β = 1 - t_t / T_D (each foot is in the air for t_t).
        """
        base = cls(**kwargs)
        h = base.zm_mm / 1000.0
        stroke = base.stroke_mm / 1000.0
        if base.gait == "discontinuous":
            period = float(theory.period_discontinuous(h, stroke, vx_mps, vz_mps))
            beta = 1.0 - float(theory.transfer_time(h, stroke, vx_mps, vz_mps)) / period
            return base.replace(period_s=period, beta=beta)
        period = float(theory.period_continuous(h, stroke, vx_mps, vz_mps, base.beta))
        return base.replace(period_s=period)

    def replace(self, **changes: Any) -> GaitParams:
        """A copy with some fields changed (validated again)."""
        values = self.to_dict()
        values.update(changes)
        return GaitParams(**values)

    def to_dict(self) -> Dict[str, Any]:
        """The fields as a plain dict, keyed as in gait files."""
        # Every field is a number or a string: a flat copy is what asdict's deep one gives,
        # at a tenth of the cost (the env calls this every cycle), and the names are
        # looked up once (dataclasses.fields builds them anew on every call).
        return {name: getattr(self, name) for name in _FIELD_NAMES}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> GaitParams:
        """Build from a mapping keyed like :meth:`to_dict`; unknown keys are refused."""
        known = set(_FIELD_NAMES)
        unknown = sorted(set(data) - known)
        if unknown:
            allowed = ", ".join(sorted(known))
            raise ParameterError(f"unknown gait parameter {unknown[0]!r}", f"allowed: {allowed}")
        values = {}
        for key, value in data.items():
            if key in PARAM_RANGES and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            values[key] = value
        return cls(**values)


_FIELD_NAMES: Tuple[str, ...] = tuple(f.name for f in fields(GaitParams))


class LegStrokes(NamedTuple):
    """Per-leg stroke ends in the vendor leg frame, mm, each ``(4,)`` in LEGS order.

    A steered gait's strokes (:func:`dogzilla_gait.policies.steer.leg_strokes`); the
    straight gait's are the parameters' own, the same for every leg.
    """

    xs_mm: np.ndarray
    xg_mm: np.ndarray
    ys_mm: np.ndarray
    yg_mm: np.ndarray


# ---------------------------------------------------------------------------------------
# Event timing
# ---------------------------------------------------------------------------------------
def lift_phases(params: GaitParams) -> np.ndarray:
    """Fraction of the cycle at which each leg lifts off (transfer start), LEGS order.

    Continuous gait: leg i touches down at its phase Φi (eqs. 24-27 for the walk,
    :func:`gait_theory.trot_phases` for the trot) and is in support for β of the cycle, so
    it lifts at F(Φi + β). Discontinuous gait: the legs transfer one at a time in the
    thesis' sequence 4-2-3-1 (rear-right, front-right, then rear-left, front-left), with a
    body-propulsion phase after each pair.
    """
    a = 1.0 - params.beta
    if params.gait == "discontinuous":
        b = _propulsion_fraction(params)
        # LEGS order FL, FR, RL, RR
        return np.array([3 * a + b, a, 2 * a + b, 0.0])
    return theory.fractional(touchdown_phases(params) + params.beta) % 1.0


def touchdown_phases(params: GaitParams) -> np.ndarray:
    """Phase Φi at which each leg touches down, LEGS order (continuous gait), cycles."""
    if params.phase_order == "trot":
        return theory.trot_phases(params.beta)
    return theory.leg_phases(params.beta)


def check_samples_per_cycle(
    params: GaitParams, sample_period_s: float, where: str = "gait"
) -> None:
    """Refuse a cycle streamed as fewer than MIN_SAMPLES_PER_CYCLE samples.

    Raises:
        ParameterError: ``params.period_s`` is too short for ``sample_period_s``.
    """
    shortest = min_period_s(sample_period_s)
    if params.period_s < shortest - 1e-9:
        raise ParameterError(
            f"{where}: period_s = {params.period_s:g} s is only "
            f"{params.period_s / sample_period_s:.1f} samples of {sample_period_s:g} s "
            f"(at least {MIN_SAMPLES_PER_CYCLE} per cycle)",
            f"use period_s >= {shortest:g} s, or a sample period <= "
            f"{params.period_s / MIN_SAMPLES_PER_CYCLE:g} s",
        )


def _propulsion_fraction(params: GaitParams) -> float:
    """Length of each of the two body-propulsion phases of the discontinuous gait, / T."""
    return (1.0 - 4.0 * (1.0 - params.beta)) / 2.0


def body_progress(params: GaitParams, t_s: np.ndarray) -> np.ndarray:
    """Unwrapped fraction of the stride the body has travelled at times ``t_s`` (cycles).

    Continuous gait: t / T. Discontinuous: advances only during the two propulsion phases
    (half a stride each), zero while a leg is in transfer.
    """
    cycles = np.asarray(t_s, dtype=float) / params.period_s
    if params.gait == "continuous":
        return cycles
    a = 1.0 - params.beta
    b = _propulsion_fraction(params)
    whole = np.floor(cycles)
    frac = cycles - whole
    xp = [0.0, 2 * a, 2 * a + b, 4 * a + b, 1.0]
    return whole + np.interp(frac, xp, [0.0, 0.0, 0.5, 0.5, 1.0])


def _transfer_profile(s: np.ndarray, shape: str) -> Tuple[np.ndarray, np.ndarray]:
    """Horizontal progress (0 -> 1) and lift (0 -> 1 -> 0) at normalised transfer time s.

    Rectangle: thesis eqs. 29-31 with t = s·Tm (forward in the second quarter, lift in the
    first quarter, carry in the second, place over the second half). Ellipse: half an
    ellipse through the same end points.
    """
    if shape == "ellipse":
        return 0.5 * (1.0 - np.cos(np.pi * s)), np.sin(np.pi * s)
    horizontal = np.clip(4.0 * (s - 0.25), 0.0, 1.0)  # eq. 29: xs, ramp, xg
    lift = np.where(s < 0.25, 4.0 * s, np.where(s < 0.5, 1.0, 2.0 - 2.0 * s))  # eq. 31
    return horizontal, lift


class StepProfile(NamedTuple):
    """Where every leg is along its step function at some times: what a gait's timing
    alone decides (period, duty factor, gait, shape, phase order), whatever its strokes,
    stance and step height.

    Attributes:
        progress: ``(..., 4)`` 0 at the lift-off end (xs, ys), 1 at touch-down (xg, yg).
        lift: ``(..., 4)`` the transfer's lift profile (0 -> 1 -> 0), 0 in support.
        support: ``(..., 4)`` True on the ground.
    """

    progress: np.ndarray
    lift: np.ndarray
    support: np.ndarray


def step_profile(params: GaitParams, t_s: np.ndarray) -> StepProfile:
    """Every leg's place along its step function at times ``t_s`` (any shape), s.

    In transfer a foot follows the step function (thesis eqs. 29-31); in support it
    returns along the ground in step with the body's progress. Only the gait's timing is
    read (see :class:`StepProfile`).
    """
    t = np.asarray(t_s, dtype=float)[..., None]
    period = params.period_s
    a = 1.0 - params.beta
    s_cycle = np.mod(t / period - lift_phases(params), 1.0)  # cycles since lift-off
    transfer = s_cycle < a
    # Support: body progress since touch-down over body progress during the whole support.
    since_touchdown = np.where(transfer, 0.0, s_cycle - a) * period
    u_now = body_progress(params, t)
    u_touchdown = body_progress(params, t - since_touchdown)
    support_span = params.beta if params.gait == "continuous" else 1.0
    back = np.clip((u_now - u_touchdown) / support_span, 0.0, 1.0)
    forward, lift = _transfer_profile(np.where(transfer, s_cycle / a, 0.0), params.shape)
    progress = np.where(transfer, forward, 1.0 - back)
    return StepProfile(progress, np.where(transfer, lift, 0.0), ~transfer)


def leg_frame_targets(
    params: GaitParams, t_s: np.ndarray, strokes: Optional[LegStrokes] = None
) -> Tuple[np.ndarray, np.ndarray]:
    """Foot targets of all legs at the given times, vendor leg frame.

    In transfer a foot follows the step function (thesis eqs. 29-31) from (xs, ys) to
    (xg, yg); in support it returns from (xg, yg) to (xs, ys) on the ground at z = zn,
    in step with the body's progress.

    Args:
        params: the gait.
        t_s: sample times, s, any shape (periodic with ``params.period_s``).
        strokes: each leg's own stroke ends (a steered gait); None: the parameters' own.

    Returns:
        ``(feet_mm, contacts)``: positions ``t_s.shape + (4, 3)`` in mm (LEGS order; x, y,
        z down) and support flags ``t_s.shape + (4,)`` (True on the ground).
    """
    return profile_targets(params, step_profile(params, t_s), strokes)


def profile_targets(
    params: GaitParams, profile: StepProfile, strokes: Optional[LegStrokes] = None
) -> Tuple[np.ndarray, np.ndarray]:
    """:func:`leg_frame_targets` from the :func:`step_profile` of ``params``' timing (the
    strokes, stance and step height are read here)."""
    progress = profile.progress
    feet = np.empty(progress.shape + (3,))
    if strokes is None:
        feet[..., 0] = params.xs_mm + (params.xg_mm - params.xs_mm) * progress
        feet[..., 1] = params.ys_mm + (params.yg_mm - params.ys_mm) * progress
    else:
        feet[..., 0] = strokes.xs_mm + (strokes.xg_mm - strokes.xs_mm) * progress
        feet[..., 1] = strokes.ys_mm + (strokes.yg_mm - strokes.ys_mm) * progress
    feet[..., 2] = params.zn_mm - params.zm_mm * profile.lift
    return feet, profile.support


def held_sample_times(n_steps: int, step_s: float, hold_s: float) -> Tuple[np.ndarray, np.ndarray]:
    """The times a zero-order hold samples at over ``n_steps`` steps, each once.

    Step ``k`` (at ``k·step_s``) holds the target sampled at the last multiple of
    ``hold_s`` before it. A hold spans several steps, so the distinct sample times are
    fewer than the steps: evaluate a target at ``times`` and index it with ``index``.

    Returns:
        ``(times, index)``: the distinct held times ``(m,)``, s, and for every step the
        position of its held time in ``times``, ``(n_steps,)``.
    """
    t = np.arange(n_steps) * step_s
    held = np.floor(t / hold_s + 1e-9) * hold_s
    # held never decreases: a new sample starts wherever it changes.
    new_sample = np.concatenate([[True], held[1:] != held[:-1]])
    return held[new_sample], np.cumsum(new_sample) - 1


def sample_times(params: GaitParams, sample_period_s: float) -> np.ndarray:
    """Sample times of one cycle, ``0, dt, 2dt, ...`` up to (not including) the period."""
    if not sample_period_s > 0:
        raise ParameterError(
            f"sample period {sample_period_s} s must be positive", "use e.g. 0.034 s"
        )
    n = max(1, int(round(params.period_s / sample_period_s)))
    return np.arange(n) * sample_period_s


def foot_trajectory(
    params: GaitParams,
    sample_period_s: float,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
    strokes: Optional[LegStrokes] = None,
) -> Tuple[np.ndarray, np.ndarray]:
    """Foot targets over one cycle in the body frame (each leg's own stroke if given).

    Returns:
        ``(feet, contacts)``: ``(N, 4, 3)`` metres (x forward, y left, z up) and ``(N, 4)``
        support flags, N = round(T / sample_period).
    """
    t = sample_times(params, sample_period_s)
    feet_mm, contacts = leg_frame_targets(params, t, strokes)
    return leg_frame_to_body(feet_mm, None, geometry), contacts


def joint_trajectory(
    params: GaitParams,
    sample_period_s: float,
    knee: str = "back",
    geometry: LegGeometry = DEFAULT_GEOMETRY,
    strokes: Optional[LegStrokes] = None,
) -> Tuple[np.ndarray, np.ndarray]:
    """Joint angles over one cycle through the vectorised IK.

    Returns:
        ``(q, contacts)``: ``(N, 4, 3)`` rad (shoulder, thigh, calf per leg, LEGS order)
        and ``(N, 4)`` support flags.
    """
    feet, contacts = foot_trajectory(params, sample_period_s, geometry, strokes)
    return joint_angles_all(feet, knee=knee, geometry=geometry), contacts
