"""The bench robot's firmware: its own IK of leg-frame foot commands, in its hidden geometry.

The firmware believes its servos are zeroed as the vendor's calibration pose says (the
project's assumed servo mapping, :func:`~dogzilla_gait.policies.kinematics.joint_to_servo`);
its geometry is the robot's own (the spec's lengths), which the client does not know. The
closed form is written here from the leg's geometry, not taken from the project's
kinematics, so the kinematics fit meets an IK it did not write:

- leg frame (mm, x forward, y left, z down, origin at the thigh joint with the shoulder at
  zero) → body frame (m): the thigh joint sits ``l1`` outboard of the shoulder axis at
  ``(±L/2, ±W/2, 0)``;
- the shoulder turns the leg plane about x: in the hip's y-z plane (y mirrored onto the
  left side) the foot is ``l1`` along the rotated lateral axis and ``h`` down the leg
  plane, so ``h = sqrt(y² + z² - l1²)`` and the shoulder angle is the angle between
  ``(l1, -h)`` and the foot's ``(y, z)``;
- thigh and calf solve the planar two-link triangle with sides l2, l3 and
  ``sqrt(x² + h²)``, knee pointing back (calf angle > 0).
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

from dogzilla_gait.policies.kinematics import LEGS

SIDES = np.array([float(leg.side) for leg in LEGS])
ENDS = np.array([float(leg.end) for leg in LEGS])


def hips_m(body_length_m: float, body_width_m: float) -> np.ndarray:
    """Shoulder-axis points of the four legs in the body frame (m, (4, 3), LEGS order)."""
    return np.stack([ENDS * body_length_m / 2, SIDES * body_width_m / 2, np.zeros(4)], axis=1)


def firmware_ik(
    feet_mm: np.ndarray,
    body_length_m: float,
    body_width_m: float,
    l1_m: float,
    l2_m: float,
    l3_m: float,
) -> Tuple[np.ndarray, np.ndarray]:
    """Joint angles (rad, (4, 3)) that put each foot at its leg-frame target (mm, (4, 3)),
    and which legs can reach theirs ((4,) bool; an unreachable leg's angles are not used)."""
    feet = np.asarray(feet_mm, dtype=float).reshape(4, 3) / 1000.0
    # Foot relative to the shoulder axis point, body frame, y mirrored onto the left side.
    forward = feet[:, 0]
    lateral = l1_m + SIDES * feet[:, 1]  # leg-frame y is "left" on both sides
    down = feet[:, 2]
    yz_sq = lateral**2 + down**2
    h = np.sqrt(np.maximum(yz_sq - l1_m**2, 0.0))
    # (lateral, -down) is (l1, -h) turned by -shoulder about x.
    shoulder = np.arctan2(-h, l1_m) - np.arctan2(-down, lateral)
    shoulder = (shoulder + np.pi) % (2 * np.pi) - np.pi
    r_sq = forward**2 + h**2
    cos_knee = (r_sq - l2_m**2 - l3_m**2) / (2 * l2_m * l3_m)
    reachable = (yz_sq > l1_m**2) & (np.abs(cos_knee) <= 1.0)
    calf = np.arccos(np.clip(cos_knee, -1.0, 1.0))
    thigh = np.arctan2(forward, h) - np.arctan2(l3_m * np.sin(calf), l2_m + l3_m * np.cos(calf))
    return np.stack([shoulder, thigh, calf], axis=1), reachable
