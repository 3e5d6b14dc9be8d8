"""``deploy --policy``: a residual policy acting every tick on what the wire reads; its
pure parts (:mod:`.plan`) and the loop on the robot (:mod:`.loop`), on the replay's
schedule, link watch and stop.
"""

from __future__ import annotations
