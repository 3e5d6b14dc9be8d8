"""Periodic gait theory of the thesis (§4.3-4.4, after De Santos et al. 2006), SI units.

One function per equation, vectorised with numpy broadcasting. Symbols: ``h`` step height
(= Zm, m), ``stroke`` Rx (m), ``vx``/``vz`` foot speeds during transfer (m/s), ``beta`` duty
factor.
"""

from __future__ import annotations

import math
from functools import lru_cache
from itertools import combinations
from typing import Optional, Sequence, Tuple

import numpy as np


def stride_length(stroke, beta):
    """Stride λ = R / β of a periodic gait (thesis eq. 13), same unit as ``stroke``."""
    return np.asarray(stroke, dtype=float) / np.asarray(beta, dtype=float)


def lsm_continuous(beta, stroke):
    """Longitudinal stability margin of the continuous wave gait (thesis eq. 14).

    S_LSM_C = (β - 3/4) · Rx / 4; negative for β < 3/4 (not statically stable).
    """
    return (np.asarray(beta, dtype=float) - 0.75) * np.asarray(stroke, dtype=float) / 4.0


def lsm_continuous_normalised(beta, stroke=1.0):
    """Normalised margin S_LSM_CN = S_LSM_C / Rx = (β - 3/4) / 4 (thesis eq. 15).

    ``stroke`` cancels out; it is accepted so the call mirrors :func:`lsm_continuous`.
    """
    return lsm_continuous(beta, stroke) / np.asarray(stroke, dtype=float)


def lsm_discontinuous(stroke):
    """Longitudinal stability margin of the discontinuous wave gait, Rx / 4 (thesis eq. 16)."""
    return np.asarray(stroke, dtype=float) / 4.0


def period_discontinuous(h, stroke, vx, vz):
    """Period of the two-phase discontinuous gait (thesis eqs. 17-18), seconds.

    T_D = 4(2h/Vz + Rx/Vx) + Rx/Vx = (8hVx + 5RxVz) / (VxVz): four leg transfers (lift,
    forward, place) and two body-propulsion phases of Rx/2 each.
    """
    h, stroke, vx, vz = (np.asarray(a, dtype=float) for a in (h, stroke, vx, vz))
    return (8.0 * h * vx + 5.0 * stroke * vz) / (vx * vz)


def transfer_time(h, stroke, vx, vz):
    """Transfer time of one leg t_t = 2h/Vz + Rx/Vx (thesis eq. 19), seconds."""
    h, stroke, vx, vz = (np.asarray(a, dtype=float) for a in (h, stroke, vx, vz))
    return 2.0 * h / vz + stroke / vx


def period_continuous(h, stroke, vx, vz, beta):
    """Period of the continuous gait T_C = t_t / (1 - β) (thesis eq. 20), seconds."""
    return transfer_time(h, stroke, vx, vz) / (1.0 - np.asarray(beta, dtype=float))


def speed_continuous(h, stroke, vx, vz, beta):
    """Body speed of the continuous gait v_C = λ / T_C (thesis eq. 22), m/s.

    v_C = λ(1 - β)VxVz / (2hVx + RxVz) with λ = Rx / β (eq. 13).
    """
    return stride_length(stroke, beta) / period_continuous(h, stroke, vx, vz, beta)


def speed_discontinuous(h, stroke, vx, vz):
    """Body speed of the discontinuous gait v_D = Rx / T_D (thesis eq. 23), m/s."""
    return np.asarray(stroke, dtype=float) / period_discontinuous(h, stroke, vx, vz)


def fractional(x):
    """The thesis' fractional function F (eq. 28).

    F(x) = frac(x) for x ≥ 0 and 1 - frac(|x|) for x < 0, so F(-0.25) = 0.75. As written
    in the thesis it gives 1 (≡ 0 modulo one cycle) at negative integers.
    """
    x = np.asarray(x, dtype=float)
    ax = np.abs(x)
    frac = ax - np.floor(ax)
    return np.where(x >= 0, frac, 1.0 - frac)


def leg_phases(beta):
    """Leg phases Φ of the +X wave gait (thesis eqs. 24-27), thesis leg order.

    Order front-left, front-right, rear-left, rear-right (the project's LEGS order):
    Φ1 = 0, Φ2 = 1/2, Φ3 = β, Φ4 = F(β - 1/2). Shape ``(..., 4)``.
    """
    b = np.asarray(beta, dtype=float)
    return np.stack([np.zeros_like(b), np.full_like(b, 0.5), b, fractional(b - 0.5)], axis=-1)


def trot_phases(beta):
    """Touch-down phases Φ of the trot, LEGS order (FL, FR, RL, RR), shape ``(..., 4)``.

    Not in the thesis (its eqs. 24-27 move one leg at a time): the diagonal pairs FL+RR
    and FR+RL touch down together, half a cycle apart, Φ = (0, 1/2, 1/2, 0). With β = 1/2
    one pair lifts as the other lands; with β > 1/2 all four feet are down for β - 1/2
    of each half cycle.
    """
    b = np.asarray(beta, dtype=float)
    half = np.full_like(b, 0.5)
    return np.stack([np.zeros_like(b), half, half, np.zeros_like(b)], axis=-1)


def lsm_trot(beta, xs, xg, ys, yg, half_length, half_width):
    """Smallest longitudinal stability margin of the ideal continuous trot, metres.

    The thesis' eq. 14 covers only its walk. In a trot one diagonal pair stands alone
    while the other transfers, for (1 - β)·T of every half cycle: the support polygon is
    then a segment and the margin minus the distance from the centre of mass to it, so
    the result is never positive (0 only when the COM lies on the diagonal). Feet of a
    pair share their leg-frame position (x, y), which runs linearly from (xg, yg) at
    touch-down to (xs, ys) at lift-off over β·T; a pair stands alone from β - 1/2 to 1/2
    cycle after its touch-down. The COM sits at the centre of the leg-frame origins,
    (±half_length, ±half_width) in the body frame, as eq. 14 assumes. For the pair
    FL+RR the distance is |b·x - a·y| / √(a² + b²) (FR+RL: |b·x + a·y|); being convex in
    time, its worst value is at one end of the two-foot stretch.

    Args:
        beta: duty factor, in [1/2, 1).
        xs, xg, ys, yg: foot x, y at lift-off and touch-down (leg frame), metres.
        half_length: a, the x of the front leg-frame origins, metres.
        half_width: b, the y of the left leg-frame origins, metres.

    Returns:
        The margin, metres (≤ 0), broadcast over the inputs.
    """
    beta, xs, xg, ys, yg, a, b = (
        np.asarray(v, dtype=float) for v in (beta, xs, xg, ys, yg, half_length, half_width)
    )
    worst = np.zeros(np.broadcast_shapes(*(v.shape for v in (beta, xs, xg, ys, yg, a, b))))
    for since_touchdown in (beta - 0.5, np.full_like(beta, 0.5)):
        u = since_touchdown / beta  # fraction of the support stroke done
        x = xg + (xs - xg) * u
        y = yg + (ys - yg) * u
        for sign in (-1.0, 1.0):
            worst = np.maximum(worst, np.abs(b * x + sign * a * y) / np.hypot(a, b))
    return -worst


def support_indicators(beta: float, n_samples: int, phases: Optional[Sequence[float]] = None):
    """Support indicators of the four legs over one period (thesis listing 13).

    Leg 1 is on the ground while ``t + Φ1·T < β·T``; every other leg's indicator is the
    same signal circularly delayed by ``Φi·N`` samples.

    Returns:
        bool array ``(n_samples, 4)``; True means the foot is on the ground.
    """
    phi = leg_phases(beta) if phases is None else np.asarray(phases, dtype=float)
    k = np.arange(n_samples)
    base = (k + phi[0] * n_samples) < beta * n_samples
    shifts = np.round(np.asarray(phi) * n_samples).astype(int)
    return np.stack([np.roll(base, s) for s in shifts], axis=-1)


# ---------------------------------------------------------------------------------------
# Stability margins (thesis §2.2, §4.4)
# ---------------------------------------------------------------------------------------
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _prepare(com_xy, feet_xy, contacts) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    com = np.asarray(com_xy, dtype=float)[..., :2]
    feet = np.asarray(feet_xy, dtype=float)[..., :2]
    n = feet.shape[-2]
    if contacts is None:
        c = np.ones(feet.shape[:-1], dtype=bool)
    else:
        c = np.asarray(contacts, dtype=bool)
    shape = com.shape[:-1]
    if shape == feet.shape[:-2] == c.shape[:-1]:  # a rollout's arrays: nothing to broadcast
        return com, feet, c
    shape = np.broadcast_shapes(shape, feet.shape[:-2], c.shape[:-1])
    return (
        np.broadcast_to(com, shape + (2,)),
        np.broadcast_to(feet, shape + (n, 2)),
        np.broadcast_to(c, shape + (n,)),
    )


def _complex_xy(xy) -> np.ndarray:
    """Points ``(..., k >= 2)`` as x + iy, ``(...)`` complex (the first two columns).

    A view when x and y are adjacent float64s (a sensor block's x, y, z), so no copy and
    no array pass; otherwise built exactly, x + i·y.
    """
    xy = np.asarray(xy)[..., :2]
    if xy.dtype == np.float64 and xy.strides[-1] == xy.itemsize:
        return xy.view(np.complex128)[..., 0]
    return xy[..., 0] + 1j * xy[..., 1]


@lru_cache(maxsize=None)
def _pair_tables(n: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs of ``n`` feet and each pair's other feet.

    Returns:
        ``(i, j, others)``: the pair indices ``(P,)`` and the other feet ``(n - 2, P)``
        (row r: each pair's r-th other foot).
    """
    pairs = list(combinations(range(n), 2))
    others = [[k for k in range(n) if k not in pair] for pair in pairs]
    i = np.array([a for a, _ in pairs], dtype=int)
    j = np.array([b for _, b in pairs], dtype=int)
    return i, j, np.array(others, dtype=int).reshape(len(pairs), max(n - 2, 0)).T.copy()


@lru_cache(maxsize=None)
def _pair_rows(n: int) -> np.ndarray:
    """:func:`_pair_tables` stacked, ``(n, P)``: each pair's two feet, then its others."""
    i, j, others = _pair_tables(n)
    rows = np.concatenate([i[None], j[None], others])
    rows.setflags(write=False)
    return rows


def static_stability_margin(com_xy, feet_xy, contacts=None):
    """Static stability margin S_SM (thesis §2.2), metres, vectorised over samples.

    Signed distance from the horizontal projection of the centre of mass to the nearest edge
    of the support polygon (the convex hull of the feet in contact): positive inside,
    negative outside. Two contacts (or several on one line) make a segment and one a point,
    so the margin is then minus the distance to it (several on one spot, within 1e-12 of
    each other: to the nearest); no contact gives ``-inf``.

    A pair of feet in contact is an edge of the hull when every other foot in contact lies
    on one side of its line (closed form, no hull algorithm); the centre of mass is outside
    when it lies on the far side of an edge. All samples and pairs are tested in one pass
    of array operations, with the samples on the last axis: numpy reduces over the pairs
    (the short first axis) in one vectorised sweep, where reducing a short last axis costs
    ten times more.

    Args:
        com_xy: centre of mass, ``(..., 2)`` (a z column, if given, is ignored).
        feet_xy: foot positions, ``(..., n, 2)`` (or ``(..., n, 3)``).
        contacts: bool ``(..., n)``, which feet are on the ground; all if None.

    Returns:
        Margin ``(...)`` in the unit of the inputs.
    """
    com, feet, c = _prepare(com_xy, feet_xy, contacts)
    shape = com.shape[:-1]
    n = feet.shape[-2]
    m = math.prod(shape)
    z = np.empty((n, m), dtype=complex)
    np.subtract(_complex_xy(feet.reshape(m, n, 2)).T, _complex_xy(com.reshape(m, 2)), out=z)
    return _margin_from_com(z, c.reshape(m, n).T).reshape(shape)


def static_stability_margin_rows(com_x, com_y, feet_x, feet_y, down) -> np.ndarray:
    """:func:`static_stability_margin` of samples laid out on the last axis, metres.

    The layout of a rollout's sensor rows transposed once (every array contiguous along
    the samples, the fastest for the passes below).

    Args:
        com_x: centre of mass x, ``(m,)``; com_y its y.
        feet_x: foot x, ``(n, m)``; feet_y their y.
        down: bool ``(n, m)``, which feet are on the ground.

    Returns:
        Margin ``(m,)`` in the unit of the inputs.
    """
    z = np.empty(np.shape(feet_x), dtype=complex)
    np.subtract(feet_x, com_x, out=z.real)
    np.subtract(feet_y, com_y, out=z.imag)
    return _margin_from_com(z, np.asarray(down, dtype=bool))


def _margin_from_com(z: np.ndarray, down: np.ndarray) -> np.ndarray:
    """The static margin ``(m,)`` of feet ``z`` relative to the COM, x + iy ``(n, m)``.

    Feet relative to the centre of mass as complex numbers: one product conj(u)·w gives
    both the dot (real part) and the cross product (imaginary part) of u and w, and with
    the COM at the origin an edge's distance needs no q. ``down`` is ``(n, m)``.
    """
    # every pair's feet in one gather, (2 + n - 2, P, m): a and b of each edge, then the
    # pair's other feet (one fancy index instead of three, for z and for down alike)
    rows = _pair_rows(len(z))
    feet, feet_down = z[rows], down[rows]
    a = feet[0]  # every pair at once, (P, m): edge from a to b
    back = a - feet[1]  # minus the edge
    back_conj = back.conj()
    # conj(back)·a: the real part is dot(edge, COM - a), which places the COM along the
    # edge; the imaginary part cross(edge, COM - a), > 0 with the COM on the edge's left
    w = back_conj * a
    cross = w.imag
    length2 = (back_conj * back).real
    length = np.sqrt(length2)
    # minus the other feet's sides, cross(back, foot - a), (n - 2, P, m): taken from a (not
    # from the COM) so that their rounding scales with the edge, as the tolerance does
    other = feet[2:]
    other -= a
    other *= back_conj
    minus_side = other.imag * feet_down[2:]  # a foot in the air constrains nothing: 0
    tol = 1e-12 * length
    if len(minus_side) == 2:  # four feet: two others, whose max and min are one call each
        left = np.maximum(minus_side[0], minus_side[1]) <= tol  # all left or on (tol >= 0)
        right = np.minimum(minus_side[0], minus_side[1]) >= -tol
    else:
        left = np.maximum.reduce(minus_side, axis=0, initial=0.0) <= tol
        right = np.minimum.reduce(minus_side, axis=0, initial=0.0) >= -tol
    valid = feet_down[0] & feet_down[1] & (length > 1e-12)
    is_edge = valid & (left | right)
    has_area = np.logical_or.reduce(valid > (left & right), axis=0)  # a contact off a line
    # The COM beyond an edge: on its right with the others on its left, or the reverse
    # (exactly on the line counts as beyond a right edge; the polygon then lies on the
    # line's other side, so the COM is outside or on the boundary, at distance 0, anyway).
    outside = np.logical_or.reduce(is_edge & ((cross < 0.0) == left), axis=0)
    # distance to the segment: the nearest point a + s·edge, s clipped into [0, 1]
    s = w.real / np.maximum(length2, 1e-300)
    np.minimum(np.maximum(s, 0.0, out=s), 1.0, out=s)
    s = s * back
    np.subtract(a, s, out=s)
    # (np.where and a plain reduction: a reduction with where= takes numpy's slow path)
    margin = np.minimum.reduce(np.where(is_edge, np.abs(s), np.inf), axis=0, initial=np.inf)
    np.negative(margin, out=margin, where=has_area <= outside)  # outside, or no area
    # No edge (one contact, or several on one spot, or none): margin is -inf there, and
    # minus the distance to the nearest foot down is the answer (-inf without one).
    # Where there is an edge it changes nothing: every foot down lies in the polygon, so
    # none is nearer than the polygon is from outside, and inside the margin is >= 0.
    nearest = np.minimum.reduce(np.where(down, np.abs(z), np.inf), axis=0, initial=np.inf)
    np.maximum(margin, np.negative(nearest, out=nearest), out=margin)
    return margin


def longitudinal_stability_margin(com_xy, feet_xy, contacts=None, direction=(1.0, 0.0)):
    """Longitudinal stability margin S_LSM (thesis §2.2), metres, vectorised.

    The smaller of the distances from the centre-of-mass projection to the front and rear
    edges of the support polygon, measured along the direction of motion (for a direction
    at an angle this is the crab margin S_CLSM). Where the centre of mass is outside the
    polygon, or the polygon has no area, the static margin (negative) is returned instead.
    """
    com, feet, c = _prepare(com_xy, feet_xy, contacts)
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    shape = com.shape[:-1]
    front = np.full(shape, -np.inf)
    rear = np.full(shape, np.inf)
    # Where the centre of mass is inside the polygon (the only case the LSM is returned),
    # the line through it along u meets the polygon's boundary at its front and rear
    # distance, and every segment between two feet in contact lies in the polygon: so
    # the farthest crossings of ALL such segments are the hull edges' crossings, and no
    # edge test is needed (the static margin makes that one).
    for i, j in combinations(range(feet.shape[-2]), 2):
        a, e = feet[..., i, :], feet[..., j, :] - feet[..., i, :]
        denom = _cross(np.broadcast_to(u, e.shape), e)
        ok = c[..., i] & c[..., j] & (np.abs(denom) > 1e-15)
        safe = np.where(ok, denom, 1.0)
        t = _cross(a - com, e) / safe
        s = _cross(a - com, np.broadcast_to(u, e.shape)) / safe
        hit = ok & (s >= -1e-12) & (s <= 1.0 + 1e-12)
        front = np.where(hit, np.maximum(front, t), front)
        rear = np.where(hit, np.minimum(rear, t), rear)
    static = static_stability_margin(com, feet, c)
    lsm = np.minimum(front, -rear)
    return np.where((static > 0) & np.isfinite(lsm), lsm, static)
