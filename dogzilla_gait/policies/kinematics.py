"""Leg kinematics of the DOGZILLA S1 (thesis §3-4), vectorised over samples and legs.

Frames (the one convention of this project)
-------------------------------------------
*Body frame*: origin at the base frame B (the centre of the four shoulder axes, where the
thesis puts the centre of mass), x forward, y left, z up, metres.

*Joint angles* ``q = (shoulder, thigh, calf)`` in radians, the thesis' (θ1, θ2, θ3):

- all zero hangs the leg straight down, the thigh joint ``L1`` outboard of the shoulder axis;
- shoulder θ1 > 0 swings the leg inwards (foot towards the body's mid-plane), on both sides;
- thigh θ2 > 0 swings the thigh forward; calf θ3 is measured from the thigh's line, > 0
  folds the foot forward, so the robot's knee points backwards (``knee="back"``).

A left and a right leg with the same angles are mirror images across the x-z plane; front
and rear legs are identical (no front/rear mirror). Only the sign of the hip's y, and of
the shoulder's axis, differ between sides.

*Mapping to thesis eq. 11*: the thesis' base frame has z along the hanging leg (down), so
for the front-left leg ``(x, y, z)_here = (Px, Py, -Pz)_thesis`` with the same angles.

*Leg frame* (the vendor's ``leg(id, [x, y, z])`` command, millimetres): origin at the
thigh joint with the shoulder at zero, x forward, y left, z down. ``LEG_LIMIT_MM`` is
expressed in it. The vendor does not document the sign of y on the right legs; this
project takes "y left" for all four legs (LEG_LIMIT is symmetric, so the limits agree
either way).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Optional, Protocol, Tuple, Union

import numpy as np

from dogzilla_gait.errors import UnreachableError

# Thesis table 9 (kinematic spec, also the Yahboom kinematics document).
BODY_LENGTH_M = 0.150  # L: front-rear shoulder spacing
BODY_WIDTH_M = 0.045  # W: left-right shoulder spacing
L1_M = 0.0316  # shoulder axis to thigh joint, lateral
L2_M = 0.060  # thigh
L3_M = 0.075  # calf


@dataclass(frozen=True)
class LegGeometry:
    """Segment lengths and hip spacing in metres (thesis table 9 by default).

    A measured robot can override any of them; the MuJoCo model is built from the same
    numbers so that its foot sites equal :func:`foot_position`.
    """

    body_length_m: float = BODY_LENGTH_M
    body_width_m: float = BODY_WIDTH_M
    l1_m: float = L1_M
    l2_m: float = L2_M
    l3_m: float = L3_M

    @property
    def max_reach_m(self) -> float:
        """Thigh joint to foot with the calf straight."""
        return self.l2_m + self.l3_m


DEFAULT_GEOMETRY = LegGeometry()


@dataclass(frozen=True)
class Leg:
    """One leg: its place in the project's leg order and its vendor identifiers.

    Attributes:
        name: short name, e.g. ``"FL"``.
        index: position in :data:`LEGS` (thesis order: FL, FR, RL, RR).
        side: +1 left, -1 right.
        end: +1 front, -1 rear.
        vendor_id: the vendor's leg number (1 left-front, 2 right-front, 3 right-rear,
            4 left-rear).
    """

    name: str
    index: int
    side: int
    end: int
    vendor_id: int

    @property
    def motor_ids(self) -> Tuple[int, int, int]:
        """Vendor motor ids in joint order (shoulder, thigh, calf).

        The vendor's second digit counts from the foot: 1 calf, 2 thigh, 3 shoulder.
        """
        return (10 * self.vendor_id + 3, 10 * self.vendor_id + 2, 10 * self.vendor_id + 1)

    def hip_position(self, geometry: LegGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
        """Shoulder-axis position in the body frame (m)."""
        return np.array(
            [self.end * geometry.body_length_m / 2, self.side * geometry.body_width_m / 2, 0.0]
        )

    def leg_frame_origin(self, geometry: LegGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
        """Origin of the vendor leg frame (thigh joint at zero shoulder) in the body frame (m)."""
        return self.hip_position(geometry) + np.array([0.0, self.side * geometry.l1_m, 0.0])


# Thesis leg order (listing 13): 1 front-left, 2 front-right, 3 back-left, 4 back-right.
LEGS: Tuple[Leg, ...] = (
    Leg("FL", 0, side=+1, end=+1, vendor_id=1),
    Leg("FR", 1, side=-1, end=+1, vendor_id=2),
    Leg("RL", 2, side=+1, end=-1, vendor_id=4),
    Leg("RR", 3, side=-1, end=-1, vendor_id=3),
)
LEG_NAMES: Tuple[str, ...] = tuple(leg.name for leg in LEGS)
JOINT_NAMES: Tuple[str, ...] = ("shoulder", "thigh", "calf")

LegLike = Union[Leg, str, int]


def get_leg(leg: LegLike) -> Leg:
    """Return the :class:`Leg` for a Leg, a name (``"FL"``) or an index (0-3)."""
    if isinstance(leg, Leg):
        return leg
    if isinstance(leg, str):
        for candidate in LEGS:
            if candidate.name == leg.upper():
                return candidate
        raise ValueError(f"unknown leg {leg!r}; expected one of {', '.join(LEG_NAMES)}")
    if isinstance(leg, (int, np.integer)) and 0 <= int(leg) < len(LEGS):
        return LEGS[int(leg)]
    raise ValueError(f"unknown leg {leg!r}; expected a name {LEG_NAMES} or an index 0-3")


# ---------------------------------------------------------------------------------------
# Servo calibration and limits
# ---------------------------------------------------------------------------------------
# Vendor MOTOR_LIMIT in the servo frame (degrees), joint order (shoulder, thigh, calf).
MOTOR_LIMIT_DEG = np.array([[-31.0, 31.0], [-66.0, 93.0], [-73.0, 57.0]])

# Servo -> joint mapping, an assumption the vendor does not document (dogzilla-s1.md):
# servo zero is the vendor calibration pose (thigh at 90° to the body = hanging straight,
# calf at 90° to the thigh), and a positive thigh servo angle swings the thigh backwards.
#   shoulder: θ1 = s1        thigh: θ2 = -s2        calf: θ3 = 90° - s3
# Check: the vendor reset pose (calf 14°, thigh 48°) gives the foot 106 mm below the thigh
# joint and 9 mm behind it, the vendor's default stance height (≈105 mm).
# A measured robot's geometry and servo zero: dogzilla_gait.policies.calibration, passed as
# ``calibration`` to the conversions below (its ``geometry`` to FK and IK).
SERVO_SIGN = np.array([1.0, -1.0, -1.0])
SERVO_OFFSET_DEG = np.array([0.0, 0.0, 90.0])


class ServoMapping(Protocol):
    """What a servo <-> joint conversion needs from a calibration (joint order arrays).

    :class:`dogzilla_gait.policies.calibration_data.Calibration` and its ``Kinematics`` are
    ones; None stands for the assumed mapping above.
    """

    @property
    def servo_offset_deg(self) -> np.ndarray: ...

    @property
    def servo_sign(self) -> np.ndarray: ...


def _servo_zero(calibration: Optional[ServoMapping]) -> Tuple[np.ndarray, np.ndarray]:
    if calibration is None:
        return SERVO_OFFSET_DEG, SERVO_SIGN
    return calibration.servo_offset_deg, calibration.servo_sign


def servo_to_joint(servo_deg: np.ndarray, calibration: Optional[ServoMapping] = None) -> np.ndarray:
    """Vendor servo angles (deg, (..., 3) in joint order) to joint angles (rad).

    ``q = offset + sign * servo`` per joint kind, from ``calibration`` (default: the
    assumed SERVO_OFFSET_DEG and SERVO_SIGN).
    """
    offset, sign = _servo_zero(calibration)
    return np.deg2rad(offset + sign * np.asarray(servo_deg, dtype=float))


def joint_to_servo(q: np.ndarray, calibration: Optional[ServoMapping] = None) -> np.ndarray:
    """Joint angles (rad, (..., 3)) to vendor servo angles (deg); inverse of servo_to_joint."""
    offset, sign = _servo_zero(calibration)
    return (np.rad2deg(np.asarray(q, dtype=float)) - offset) * sign


def joint_limits_rad(calibration: Optional[ServoMapping] = None) -> np.ndarray:
    """Joint ranges (rad, rows shoulder/thigh/calf, columns low/high): MOTOR_LIMIT mapped
    through the servo zero of ``calibration``."""
    ends = servo_to_joint(MOTOR_LIMIT_DEG.T, calibration)  # (2, 3): both ends of every joint
    return np.sort(ends, axis=0).T


# Joint ranges (rad), rows (shoulder, thigh, calf), columns (low, high).
JOINT_LIMITS_RAD: np.ndarray = joint_limits_rad()
JOINT_LIMITS_RAD.setflags(write=False)

# Vendor LEG_LIMIT (library 2.0.7, the stricter y), leg frame, mm: rows x, y, z.
LEG_LIMIT_MM = np.array([[-35.0, 35.0], [-18.0, 18.0], [75.0, 115.0]])
LEG_LIMIT_MM.setflags(write=False)
DEFAULT_STANCE_Z_MM = 105.0


def within_joint_limits(
    q: np.ndarray, tol_rad: float = 1e-9, calibration: Optional[ServoMapping] = None
) -> np.ndarray:
    """True where all three joint angles of ``q`` (..., 3) are inside the joint ranges
    (JOINT_LIMITS_RAD, or those of ``calibration``)."""
    q = np.asarray(q, dtype=float)
    limits = JOINT_LIMITS_RAD if calibration is None else joint_limits_rad(calibration)
    lo, hi = limits[:, 0], limits[:, 1]
    return np.all((q >= lo - tol_rad) & (q <= hi + tol_rad), axis=-1)


def within_leg_limit(p_leg_mm: np.ndarray, tol_mm: float = 1e-9) -> np.ndarray:
    """True where a leg-frame foot position (mm, (..., 3)) is inside LEG_LIMIT_MM."""
    p = np.asarray(p_leg_mm, dtype=float)
    lo, hi = LEG_LIMIT_MM[:, 0], LEG_LIMIT_MM[:, 1]
    return np.all((p >= lo - tol_mm) & (p <= hi + tol_mm), axis=-1)


# ---------------------------------------------------------------------------------------
# Forward and inverse kinematics
# ---------------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _all_leg_arrays(geometry: LegGeometry) -> Tuple[np.ndarray, np.ndarray]:
    """Hip positions (4, 3) and side signs (4,) of all legs, read-only (computed once:
    a closed loop asks for them every control tick)."""
    hips = np.stack([leg.hip_position(geometry) for leg in LEGS])
    sides = np.array([float(leg.side) for leg in LEGS])
    hips.setflags(write=False)
    sides.setflags(write=False)
    return hips, sides


def _leg_arrays(legs: Union[LegLike, None], geometry: LegGeometry) -> Tuple[np.ndarray, ...]:
    """Hip positions (n, 3) and side signs (n,) for one leg or all legs (``None``)."""
    if legs is None:
        return _all_leg_arrays(geometry)
    leg = get_leg(legs)
    return leg.hip_position(geometry), np.array(float(leg.side))


def _fk(q: np.ndarray, hip: np.ndarray, side: np.ndarray, g: LegGeometry) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    t1, t2, t3 = q[..., 0], q[..., 1], q[..., 2]
    # Sagittal plane: forward reach and downward reach of the thigh + calf chain.
    reach_x = g.l2_m * np.sin(t2) + g.l3_m * np.sin(t2 + t3)
    reach_down = g.l2_m * np.cos(t2) + g.l3_m * np.cos(t2 + t3)
    c1, s1 = np.cos(t1), np.sin(t1)
    out = np.empty(q.shape, dtype=float)
    out[..., 0] = hip[..., 0] + reach_x
    out[..., 1] = hip[..., 1] + side * (g.l1_m * c1 - s1 * reach_down)
    out[..., 2] = hip[..., 2] - g.l1_m * s1 - c1 * reach_down
    return out


def foot_position(
    q: np.ndarray, leg: LegLike, geometry: LegGeometry = DEFAULT_GEOMETRY
) -> np.ndarray:
    """Forward kinematics of one leg (thesis eq. 11, in the body frame above).

    Args:
        q: joint angles (rad), shape ``(..., 3)``: shoulder, thigh, calf.
        leg: the leg (a :class:`Leg`, its name or its index).
        geometry: segment lengths (thesis table 9 by default).

    Returns:
        Foot position (m), shape ``(..., 3)``, body frame.
    """
    hip, side = _leg_arrays(leg, geometry)
    return _fk(q, hip, side, geometry)


def foot_positions(q: np.ndarray, geometry: LegGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """Forward kinematics of all legs: ``q`` (..., 4, 3) in LEGS order -> feet (..., 4, 3) m."""
    hips, sides = _leg_arrays(None, geometry)
    return _fk(q, hips, sides, geometry)


def _ik(
    p: np.ndarray, hip: np.ndarray, side: np.ndarray, g: LegGeometry, knee: str
) -> Tuple[np.ndarray, np.ndarray]:
    if knee not in ("back", "front"):
        raise ValueError(f"knee must be 'back' or 'front', got {knee!r}")
    d = np.asarray(p, dtype=float) - hip
    dx = d[..., 0]
    dy = side * d[..., 1]  # mirror right legs onto the left-leg equations
    dz = d[..., 2]
    # Abduction from the y-z projection: |(dy, dz)|² = L1² + reach_down².
    yz_sq = dy * dy + dz * dz
    reach_down = np.sqrt(np.maximum(yz_sq - g.l1_m**2, 0.0))
    t1 = np.arctan2(-reach_down, g.l1_m) - np.arctan2(dz, dy)
    t1 = (t1 + np.pi) % (2 * np.pi) - np.pi
    # Planar two-link problem in the leg plane (law of cosines).
    r_sq = dx * dx + reach_down * reach_down
    cos3 = (r_sq - g.l2_m**2 - g.l3_m**2) / (2 * g.l2_m * g.l3_m)
    reachable = (yz_sq >= g.l1_m**2) & (np.abs(cos3) <= 1.0 + 1e-12)
    # (np.minimum/np.maximum and a filled array: np.clip and np.stack without their
    # overhead, the same numbers; a closed loop solves four legs every control tick)
    t3 = np.arccos(np.minimum(np.maximum(cos3, -1.0), 1.0))
    if knee == "front":
        t3 = -t3
    t2 = np.arctan2(dx, reach_down) - np.arctan2(g.l3_m * np.sin(t3), g.l2_m + g.l3_m * np.cos(t3))
    q = np.empty(t1.shape + (3,))
    q[..., 0], q[..., 1], q[..., 2] = t1, t2, t3
    return q, reachable


def joint_angles(
    p: np.ndarray,
    leg: LegLike,
    knee: str = "back",
    geometry: LegGeometry = DEFAULT_GEOMETRY,
    return_mask: bool = False,
):
    """Closed-form inverse kinematics of one leg (thesis §4.2, solved analytically).

    The abduction angle comes from the y-z projection, then thigh and calf from the planar
    two-link problem by the law of cosines. Replaces the thesis' numerical solve of eq. 12.

    Args:
        p: foot targets (m), shape ``(..., 3)``, body frame.
        leg: the leg (a :class:`Leg`, its name or its index).
        knee: ``"back"`` (the robot's branch, calf angle > 0) or ``"front"``.
        geometry: segment lengths.
        return_mask: if True, return ``(q, reachable)`` and never raise; unreachable targets
            then hold the angles of the nearest stretched pose.

    Returns:
        Joint angles (rad), shape ``(..., 3)``; with ``return_mask`` also a bool mask ``(...)``.

    Raises:
        UnreachableError: a target is out of reach (only without ``return_mask``).
    """
    return _solve(p, leg, knee, geometry, return_mask)


def joint_angles_all(
    p: np.ndarray,
    knee: str = "back",
    geometry: LegGeometry = DEFAULT_GEOMETRY,
    return_mask: bool = False,
):
    """Inverse kinematics of all legs at once: ``p`` (..., 4, 3) in LEGS order, metres.

    Same conventions and errors as :func:`joint_angles`.
    """
    return _solve(p, None, knee, geometry, return_mask)


def _solve(
    p: np.ndarray, leg: Optional[LegLike], knee: str, geometry: LegGeometry, return_mask: bool
):
    """:func:`_ik` of one leg (``leg``) or all four (None); raise or mask what is unreachable."""
    hips, sides = _leg_arrays(leg, geometry)
    q, reachable = _ik(p, hips, sides, geometry, knee)
    if return_mask:
        return q, reachable
    _raise_unreachable(p, reachable)
    return q


def _raise_unreachable(p: np.ndarray, reachable: np.ndarray) -> None:
    if np.all(reachable):
        return
    mask = np.atleast_1d(reachable)
    targets = np.asarray(p, dtype=float).reshape(mask.shape + (3,))
    bad = np.argwhere(~mask)
    first = tuple(int(i) for i in bad[0])
    raise UnreachableError(
        f"{len(bad)} foot target(s) out of reach, first at index {first}: "
        f"{np.round(targets[first], 4).tolist()} m",
        "keep targets within the leg workspace (LEG_LIMIT_MM in the leg frame)",
    )


# ---------------------------------------------------------------------------------------
# Frame helpers and the workspace
# ---------------------------------------------------------------------------------------
def body_to_leg_frame(
    p_body_m: np.ndarray, leg: Union[LegLike, None] = None, geometry: LegGeometry = DEFAULT_GEOMETRY
) -> np.ndarray:
    """Body-frame foot positions (m) to vendor leg-frame positions (mm, z down).

    With ``leg=None`` the input is ``(..., 4, 3)`` in LEGS order.
    """
    origins = _leg_frame_origins(leg, geometry)
    d = (np.asarray(p_body_m, dtype=float) - origins) * 1000.0
    d[..., 2] = -d[..., 2]
    return d


def leg_frame_to_body(
    p_leg_mm: np.ndarray, leg: Union[LegLike, None] = None, geometry: LegGeometry = DEFAULT_GEOMETRY
) -> np.ndarray:
    """Vendor leg-frame positions (mm, z down) to body-frame positions (m); see above."""
    d = np.array(p_leg_mm, dtype=float) / 1000.0
    d[..., 2] = -d[..., 2]
    return d + _leg_frame_origins(leg, geometry)


@lru_cache(maxsize=16)
def _all_leg_frame_origins(geometry: LegGeometry) -> np.ndarray:
    origins = np.stack([candidate.leg_frame_origin(geometry) for candidate in LEGS])
    origins.setflags(write=False)  # shared by every caller
    return origins


def _leg_frame_origins(leg: Union[LegLike, None], geometry: LegGeometry) -> np.ndarray:
    if leg is None:
        return _all_leg_frame_origins(geometry)
    return get_leg(leg).leg_frame_origin(geometry)


def sample_workspace(
    n: int,
    leg: LegLike = "FL",
    rng: Union[np.random.Generator, int, None] = None,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
) -> Tuple[np.ndarray, np.ndarray]:
    """Sample joint angles uniformly inside JOINT_LIMITS_RAD and map them through FK.

    This is how the thesis draws its leg workspace (fig. 10).

    Returns:
        ``(q, feet)``: joint angles (n, 3) rad and foot positions (n, 3) m, body frame.
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    q = gen.uniform(JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1], size=(n, 3))
    return q, foot_position(q, leg, geometry)


def sample_leg_limit_box(n: int, rng: Union[np.random.Generator, int, None] = None) -> np.ndarray:
    """Sample leg-frame foot positions (mm, (n, 3)) uniformly inside LEG_LIMIT_MM."""
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return gen.uniform(LEG_LIMIT_MM[:, 0], LEG_LIMIT_MM[:, 1], size=(n, 3))
