"""A safety stop inside a loop on the robot, and the step check every loop makes before a send.

Each loop on the robot (the steered replay, the residual closed loop, the command
policy's loop) raises :class:`Halt` where a limit breaks mid-run, so its way out sends
stop and stand before the error is reported; :func:`checked_step` is the check of the
servo step from the target sent last to the next sample's bytes, decoded as the robot
reads them.
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import numpy as np

from dogzilla_gait.deploy.wire.frames import continuity_violations, sent_targets
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies.calibration_data import Calibration


class Halt(Exception):
    """A safety stop inside the loop (kept until stop and stand are out)."""

    def __init__(self, error: SafetyError) -> None:
        super().__init__(error.cause)
        self.error = error


def checked_step(
    frames: List[bytes],
    previous: Optional[Tuple[np.ndarray, np.ndarray]],
    calibration: Optional[Calibration],
    period_s: float,
    k: int,
    fix: str,
) -> Tuple[np.ndarray, np.ndarray]:
    """The joints and feet of sample ``k``'s frames (decoded), or :class:`Halt` if a joint
    steps from ``previous`` further than the servos follow in ``period_s`` (``fix`` is the
    error's fix line)."""
    joints, feet = sent_targets([frames], calibration)
    if previous is not None:
        problems = continuity_violations(
            np.concatenate([previous[0], joints]),
            np.concatenate([previous[1], feet]),
            period_s,
            first_sample=k - 1,
        )
        if problems:
            raise Halt(
                SafetyError(
                    "a target jumps further than the servos can follow, not sent: "
                    + "; ".join(problems),
                    fix,
                )
            )
    return joints, feet
