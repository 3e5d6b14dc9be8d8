"""The logs deploy writes, as their readers know them: kind, schema version, file name.

Three JSON-lines logs, each opened by a ``header`` record that carries its ``kind`` and
``schema_version``: ``deploy --log RUN.jsonl`` (:mod:`~dogzilla_gait.deploy.replay.run_log`,
read by ``dogzilla-gait compare``), ``calibrate --kinematics``
(:mod:`~dogzilla_gait.deploy.calibration.kinematic_session`) and ``calibrate --stand |
--floor`` (:mod:`~dogzilla_gait.deploy.calibration.servo_session`), read by
``dogzilla-gait fit``. The writers and the readers (``identify/``) both import this
module, so neither imports the other's internals. Standard library only.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LogSchema:
    """One kind of log.

    Attributes:
        kind: the header's ``kind``.
        version: the header's ``schema_version``; a reader refuses any other.
    """

    kind: str
    version: int


@dataclass(frozen=True)
class SessionLog(LogSchema):
    """A calibration session's log, which has a fixed name in the session's folder.

    Attributes:
        file_name: its name in the folder (``calibrate --out DIR``, ``fit DIR``).
    """

    file_name: str


RUN_LOG = LogSchema(kind="dogzilla-gait/run", version=1)
KINEMATICS_LOG = SessionLog(kind="kinematics", version=1, file_name="kinematics.jsonl")
SERVO_LOG = SessionLog(kind="servos", version=1, file_name="servos.jsonl")
# A servo log's header ``mode``: lifted onto a stand, or standing on the floor.
SERVO_MODES = ("stand", "floor")
# The plan's stand pose held after the ramp in, so the first segment starts at rest: a
# servo 40-65 ms behind its commands is still moving when the ramp's last row is sent,
# and a replay that starts the segment from rest at its first read-back would miss that
# motion, then hold the joint off inside the deadband for the whole segment. A servo
# log's first commands are this hold.
SERVO_SETTLE_S = 0.5
