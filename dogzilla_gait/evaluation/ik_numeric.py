"""Numerical inverse kinematics, the thesis' own method (§4.2): a least-squares solve of eq. 12.

The thesis obtains the joint angles by solving the three equations of its forward model
(eq. 11) for a target foot position numerically (MATLAB ``fsolve``, Python
``scipy.optimize.least_squares``); this module does the same, one target at a time. It is
deliberately independent of :mod:`dogzilla_gait.policies.kinematics`: eq. 11 is written
out here as the thesis prints it, so the module serves as the oracle that the closed-form,
vectorised IK is tested and benchmarked against (``dogzilla-gait bench ik``). Nothing on
the robot needs it.

SciPy is imported inside :func:`solve_least_squares` only, so importing this module costs
nothing on the robot (which has no SciPy).
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from dogzilla_gait.errors import DogzillaError
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    JOINT_LIMITS_RAD,
    LegGeometry,
    LegLike,
    get_leg,
)

# Start of every solve: the middle of the joint ranges (knee-back branch, foot below the
# shoulder), as a user of the thesis' fsolve would pick without knowing the answer.
DEFAULT_START_RAD: np.ndarray = JOINT_LIMITS_RAD.mean(axis=1)
DEFAULT_START_RAD.setflags(write=False)


def thesis_eq11(q: np.ndarray, geometry: LegGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """Thesis eq. 11 as printed: (Px, Py, Pz) of the front-left foot in the thesis' frame.

    The thesis' base frame has z along the hanging leg (down), so ``Pz > 0`` below the body.

    Args:
        q: joint angles (θ1, θ2, θ3) in rad, shape ``(..., 3)``.
        geometry: segment lengths and hip spacing (m).

    Returns:
        ``(..., 3)`` array of (Px, Py, Pz) in metres.
    """
    q = np.asarray(q, dtype=float)
    t1, t2, t3 = q[..., 0], q[..., 1], q[..., 2]
    s1, c1 = np.sin(t1), np.cos(t1)
    s2, c2 = np.sin(t2), np.cos(t2)
    s3, c3 = np.sin(t3), np.cos(t3)
    s23 = np.sin(t2 + t3)
    g = geometry
    px = g.body_length_m / 2 + g.l3_m * s23 + g.l2_m * s2
    py = (
        g.body_width_m / 2 + g.l3_m * (s1 * s2 * s3 - c2 * c3 * s1) + g.l1_m * c1 - g.l2_m * c2 * s1
    )
    pz = g.l1_m * s1 - g.l3_m * (c1 * s2 * s3 - c1 * c2 * c3) + g.l2_m * c1 * c2
    return np.stack([px, py, pz], axis=-1)


def thesis_foot_position(
    q: np.ndarray, leg: LegLike, geometry: LegGeometry = DEFAULT_GEOMETRY
) -> np.ndarray:
    """Eq. 11 carried to any leg and to the project's body frame (m, z up).

    The thesis states eq. 11 for the front-left leg; the right legs are its mirror image
    across the x-z plane and the rear legs the same leg moved back by L (the convention of
    :mod:`dogzilla_gait.policies.kinematics`), and ``z_here = -Pz``.
    """
    chosen = get_leg(leg)
    p = thesis_eq11(q, geometry)
    x = p[..., 0] - (geometry.body_length_m if chosen.end < 0 else 0.0)
    y = chosen.side * p[..., 1]
    z = -p[..., 2]
    return np.stack([x, y, z], axis=-1)


def solve_least_squares(
    target_m: np.ndarray,
    leg: LegLike,
    start_rad: Optional[np.ndarray] = None,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
    tol: float = 1e-12,
) -> Tuple[np.ndarray, float]:
    """Joint angles that put one foot at ``target_m``: eq. 12 solved by least squares.

    Eq. 12 is eq. 11 set equal to the target, ``P(θ) - P_target = 0``; it is solved with
    ``scipy.optimize.least_squares`` (Levenberg-Marquardt, finite-difference Jacobian) from
    ``start_rad``, as the thesis does.

    Args:
        target_m: one foot target (3,), body frame, metres.
        leg: the leg (a Leg, its name or its index).
        start_rad: initial joint angles (3,); the middle of JOINT_LIMITS_RAD by default.
        geometry: segment lengths.
        tol: ``xtol``, ``ftol`` and ``gtol`` of the solver.

    Returns:
        ``(q, residual_m)``: joint angles (3,) in rad and the remaining foot-position error.

    Raises:
        DogzillaError: SciPy is not installed.
    """
    try:
        from scipy.optimize import least_squares
    except ImportError:
        raise DogzillaError(
            "the numerical IK needs SciPy, which is not installed",
            "pip install scipy (or the dev extra: pip install -e '.[dev]')",
        ) from None
    target = np.asarray(target_m, dtype=float).reshape(3)
    x0 = DEFAULT_START_RAD if start_rad is None else np.asarray(start_rad, dtype=float)

    def residual(q: np.ndarray) -> np.ndarray:
        return thesis_foot_position(q, leg, geometry) - target

    result = least_squares(residual, x0, method="lm", xtol=tol, ftol=tol, gtol=tol)
    q = np.asarray(result.x, dtype=float)
    return q, float(np.linalg.norm(residual(q)))


def solve_many(
    targets_m: np.ndarray,
    leg: LegLike,
    start_rad: Optional[np.ndarray] = None,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
) -> Tuple[np.ndarray, np.ndarray]:
    """:func:`solve_least_squares` for every target of ``(..., 3)``, one solve each.

    Returns:
        ``(q, residual_m)`` of shapes ``(..., 3)`` and ``(...)``.
    """
    targets = np.asarray(targets_m, dtype=float)
    flat = targets.reshape(-1, 3)
    q = np.empty_like(flat)
    residual = np.empty(len(flat))
    for i, target in enumerate(flat):
        q[i], residual[i] = solve_least_squares(target, leg, start_rad, geometry)
    return q.reshape(targets.shape), residual.reshape(targets.shape[:-1])
