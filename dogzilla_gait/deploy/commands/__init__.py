"""deploy's command line, on top of its rooms: ``deploy``, ``calibrate`` and ``drive``.

Each module turns the parsed arguments into a typed request and hands it to the rooms
below (none of which imports this package); it stays on the robot side, so the Pi runs
these commands with Python 3.8, numpy and pyserial alone.
"""

from __future__ import annotations
