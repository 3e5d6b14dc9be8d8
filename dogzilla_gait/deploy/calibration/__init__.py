"""``dogzilla-gait calibrate``: the sessions a calibration is fitted to, on the robot.

:mod:`.kinematic_session` (``--kinematics``: foot commands and the servo angles the
firmware chose), :mod:`.servo_session` (``--stand`` / ``--floor``: servo commands and
their read-backs); the ``calibrate`` command is
:mod:`dogzilla_gait.deploy.commands.calibrate`. Their logs' schemas are in
:mod:`dogzilla_gait.deploy.log_schemas`.
"""

from __future__ import annotations
