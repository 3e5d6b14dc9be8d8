"""``deploy --policy`` and ``drive --policy`` of a command policy: one decision every half
cycle, on the robot.

``plan.py`` holds the pure parts (the policy checked, the half cycles' commands, a
decision, ramps, link budget), ``loop.py`` the run on the robot, ``deploy.py`` the checks
of a ``deploy`` request before the port opens, ``drive.py`` the keys' command and the
checks of a ``drive`` request.
"""

from __future__ import annotations
