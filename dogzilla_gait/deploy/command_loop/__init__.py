"""``deploy --policy`` of a command policy: one decision every half cycle, on the robot.

``plan.py`` holds the pure parts (the policy checked, the half cycles' commands, a
decision, ramps, link budget), ``loop.py`` the run on the robot, ``deploy.py`` the checks
of the request before the port opens.
"""

from __future__ import annotations
