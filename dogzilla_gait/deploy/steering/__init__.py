"""Steering on the robot: deploy a command schedule (vx, vy, wz) or drive from the keyboard.

``schedule`` (the commands and the gait each one walks), ``cycles`` (each cycle's gait and
the checks across a change), ``heading`` (the heading-hold PI), ``corrections`` (its
correction of each next cycle, and the check of every change with corrections; deploy's
and drive's), ``stream`` (the samples, cycle by cycle), ``plan`` (deploy's cycles and the
check of every change a run can ask): pure; ``loop`` (on the robot), ``deploy``
(``deploy --vx/--vy/--yaw-rate/--path``), ``keys`` and ``drive`` (``dogzilla-gait drive``
over a table; its command line is :mod:`dogzilla_gait.deploy.commands.drive`).
"""

from __future__ import annotations
