"""The robot's wire: what goes over the 115200-baud link and how it is sent.

Pure parts (:mod:`.registers`, :mod:`.bytemaps`, :mod:`.protocol`, :mod:`.frames`,
:mod:`.link_budget`, :mod:`.firmware`) under thin hardware classes (:mod:`.link`'s
``SerialLink``, :mod:`.driver`'s ``Dogzilla``, with :mod:`.portlock`, :mod:`.session` and
:mod:`.stopping` for one program on the port and stop and stand on every way out). It
knows nothing of what is sent over it: no replay, closed loop, calibration or emulator.
"""

from __future__ import annotations
