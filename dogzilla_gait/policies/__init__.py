"""Pure-numpy gait machinery: kinematics, step-function gait, gait theory, gait files.

Runs on the robot (Python 3.8, numpy 1.24): no MuJoCo, gymnasium or torch here.
"""

from __future__ import annotations
