"""A gait replayed on the robot: the plan (:mod:`.plan`, pure), the real-time loop
(:mod:`.loop`), the ``--log`` record (:mod:`.log_budget`, :mod:`.run_log`) and the
session on an open port that ``deploy`` and the closed loop share (:mod:`.on_robot`).
"""

from __future__ import annotations
