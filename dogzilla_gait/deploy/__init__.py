"""What runs on the robot's Raspberry Pi (Python 3.8, numpy and pyserial only).

Rooms, bottom up; each imports only the ones below it (the import-linter contracts in
``pyproject.toml``):

- :mod:`~dogzilla_gait.deploy.wire`: the robot's wire: registers, byte maps, frames and
  their limit checks, the serial link, the port lock, the driver and its stop and stand;
- :mod:`~dogzilla_gait.deploy.replay`: a gait replayed on a fixed schedule: its plan, the
  real-time loop, its log, the session on the robot;
- :mod:`~dogzilla_gait.deploy.closed_loop`: a residual policy acting every tick on what
  the wire reads;
- :mod:`~dogzilla_gait.deploy.steering`: twist commands, paths, heading hold, the keys;
- :mod:`~dogzilla_gait.deploy.command_loop`: a command policy deciding every half cycle;
- :mod:`~dogzilla_gait.deploy.calibration`: the sessions ``dogzilla-gait fit`` is fitted
  to;
- :mod:`~dogzilla_gait.deploy.commands`: the command line on top: ``deploy``,
  ``calibrate`` and ``drive``.

:mod:`~dogzilla_gait.deploy.log_schemas` names the logs deploy writes, for their readers.
The emulator (:mod:`dogzilla_gait.emulator`) stays on the PC and is never imported here.
"""

from __future__ import annotations
