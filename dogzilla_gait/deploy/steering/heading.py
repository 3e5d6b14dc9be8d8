"""Heading hold: a PI on the heading error whose correction enters the next cycle's yaw rate
(pure, numpy and math only).

The reference heading is the commanded yaw rate integrated over the time each cycle was
played (:meth:`HeadingHold.advance`), from the heading the robot has when the gait starts:
a path's turns end on their intended headings, and ``wz = 0`` holds the heading it has.
At every cycle boundary the IMU yaw read last gives the error ``e = wrap(ref - yaw)``
(wrapped to [-180, 180) deg) and the correction

    u = kp * e + ki * integral(e dt)        (rad/s, e in rad)

which is quantised to :attr:`HeadingGains.step_radps`, changed by at most
``slew_steps`` steps per cycle, and kept inside ``[lo, hi]`` (the room the table's box
leaves around the command, and ``max_radps``). Quantised and slew-limited, the
corrections a run can ask are a finite set, every one (and every change between two of
them) checked before the port opens. The integral only grows while the correction is not
held at a limit (conditional integration: no wind-up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np


def wrap_deg(angle_deg: float) -> float:
    """``angle_deg`` wrapped to [-180, 180) deg."""
    return float((angle_deg + 180.0) % 360.0 - 180.0)


@dataclass(frozen=True)
class HeadingGains:
    """The heading PI's gains and limits.

    Attributes:
        kp_per_s: proportional gain, (rad/s of yaw rate) per rad of heading error.
        ki_per_s2: integral gain, (rad/s) per (rad s).
        max_radps: largest correction, rad/s.
        step_radps: the corrections' quantum, rad/s.
        slew_steps: most quanta the correction changes by from one cycle to the next.
    """

    kp_per_s: float = 1.0
    ki_per_s2: float = 0.2
    max_radps: float = 0.3
    step_radps: float = 0.05
    slew_steps: int = 2

    def levels(self, lo: float, hi: float) -> List[float]:
        """Every correction the PI can ask inside ``[lo, hi]``, rad/s (0 included)."""
        n = int(math.floor(self.max_radps / self.step_radps + 1e-9))
        values = [j * self.step_radps for j in range(-n, n + 1)]
        return [v for v in values if lo - 1e-9 <= v <= hi + 1e-9]


class HeadingHold:
    """The heading PI of one run (module doc).

    Args:
        gains: gains and limits.
    """

    def __init__(self, gains: HeadingGains = HeadingGains()) -> None:
        self.gains = gains
        self.reference_deg: Optional[float] = None
        self.integral_rad_s = 0.0
        self.correction_radps = 0.0
        self.last_error_deg = 0.0

    def start(self, yaw_deg: float) -> None:
        """Hold the heading the robot has now."""
        self.reference_deg = float(yaw_deg)

    def advance(self, wz_radps: float, dt_s: float) -> None:
        """Integrate the commanded yaw rate over ``dt_s`` into the reference."""
        if self.reference_deg is not None:
            self.reference_deg = wrap_deg(self.reference_deg + math.degrees(wz_radps * dt_s))

    def update(self, yaw_deg: Optional[float], dt_s: float, room: Tuple[float, float]) -> float:
        """The correction for the next cycle, rad/s, from the yaw read last.

        Args:
            yaw_deg: the IMU yaw, deg (None: no fresh reading; the correction is kept).
            dt_s: the time since the last update (the cycle that ended), s.
            room: (lo, hi) corrections the table's box leaves around the command, rad/s.
        """
        g = self.gains
        lo = max(-g.max_radps, room[0])
        hi = min(g.max_radps, room[1])
        previous = self.correction_radps
        if yaw_deg is None or self.reference_deg is None:
            return self._settle(previous, previous, lo, hi)
        error_deg = wrap_deg(self.reference_deg - float(yaw_deg))
        self.last_error_deg = error_deg
        error = math.radians(error_deg)
        integral = self.integral_rad_s + error * dt_s
        wanted = g.kp_per_s * error + g.ki_per_s2 * integral
        out = self._settle(wanted, previous, lo, hi)
        if abs(out - wanted) <= g.step_radps / 2 + 1e-12:  # not held at a limit: integrate
            self.integral_rad_s = integral
        return out

    def _settle(self, wanted: float, previous: float, lo: float, hi: float) -> float:
        """Quantise, slew-limit and keep ``wanted`` inside [lo, hi]; remember it."""
        g = self.gains
        step = g.step_radps
        most = g.slew_steps * step
        value = float(np.clip(wanted, previous - most, previous + most))
        levels = g.levels(lo, hi)
        near = [v for v in levels if abs(v - previous) <= most + 1e-9] or levels or [0.0]
        out = min(near, key=lambda v: (abs(v - value), abs(v)))
        self.correction_radps = out
        return out
