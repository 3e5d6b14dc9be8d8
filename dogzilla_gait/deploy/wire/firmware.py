"""What the robot's firmware does that its registers do not say: where it stands.

The stand command (0x5D = 1) puts the servos in the vendor's "reset" pose; deploy ramps
from it, calibration plans around it, the emulator's firmware goes there, and the fits
start from it. Pure (numpy and :mod:`dogzilla_gait.policies`).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from dogzilla_gait.policies.calibration_data import Calibration
from dogzilla_gait.policies.kinematics import (
    body_to_leg_frame,
    foot_position,
    joint_angles,
    joint_to_servo,
    leg_frame_to_body,
    servo_to_joint,
)

# Vendor "reset" pose (dogzilla-s1.md), servo degrees, joint order (shoulder, thigh, calf).
STAND_SERVO_DEG = np.array([0.0, 48.0, 14.0])
# Where that pose puts a foot on the assumed robot (leg frame, mm): about 9 mm behind and
# 106 mm below the thigh joint.
STAND_FEET_MM = body_to_leg_frame(foot_position(servo_to_joint(STAND_SERVO_DEG), "FL"), "FL")


def stand_servo_deg(calibration: Optional[Calibration] = None) -> np.ndarray:
    """The servo angles (deg, joint order) of the firmware's standing pose.

    The firmware stands its feet where the vendor reset pose puts them on the assumed
    robot (:data:`STAND_FEET_MM`); a robot of another geometry or servo zero reaches that
    foot position with other servo angles, which its firmware IK gives.
    """
    if calibration is None or calibration.kinematics.is_default():
        return STAND_SERVO_DEG.copy()
    g = calibration.geometry
    q = joint_angles(leg_frame_to_body(STAND_FEET_MM, "FL", g), "FL", geometry=g)
    return np.asarray(joint_to_servo(q, calibration))
