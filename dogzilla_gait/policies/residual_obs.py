"""The residual policy's observation: what the driver reads through the wire, every tick.

``DogzillaResidual-v0`` and a closed loop on the robot build the observation of a residual
policy with the same function, :func:`residual_observation`, from the same readings in
the same units: IMU roll and pitch as the robot's registers report them (float32 degrees,
``IMU_ROLL``/``IMU_PITCH``), the commanded speed, the gait phase the driver keeps itself,
the action it sent last, and optionally the twelve servo angles read back (rad).

What the wire delays (the IMU, the servo read-backs) reaches the driver some ticks late;
:class:`WireDelay` is that delay line. The env puts every reading through it to emulate
the wire; on the robot the wire itself delays, so the driver feeds what it read straight
into :func:`residual_observation`. Roll and pitch rates are differences of consecutive
(delayed) readings over the tick, so they need no gyro register.

Layout (``observation_layout``), each entry divided by its scale:

| idx | entry | unit / scale |
|---|---|---|
| 0 | IMU roll (delayed) | rad / 0.5 |
| 1 | IMU pitch (delayed) | rad / 0.5 |
| 2 | roll rate: difference of the last two delayed readings / tick | rad/s / 2 |
| 3 | pitch rate, likewise | rad/s / 2 |
| 4 | commanded speed V_ref | m/s / 0.2 |
| 5 | sin(2π·phase) of the trajectory generator | 1 |
| 6 | cos(2π·phase) | 1 |
| 7.. | the previous action | 1 |
| .. | optional: the twelve servo angles read back (delayed), actuator order | rad / 1 |
"""

from __future__ import annotations

import math
from collections import deque
from typing import Deque, List, Optional, Tuple

import numpy as np

ANGLE_SCALE_RAD = 0.5
RATE_SCALE_RADPS = 2.0
SPEED_SCALE_MPS = 0.2
JOINT_SCALE_RAD = 1.0
OBS_BOUND = 10.0
N_SERVOS = 12

# (name, unit, scale) of the fixed head of the observation, in order.
HEAD_FIELDS: Tuple[Tuple[str, str, float], ...] = (
    ("imu_roll_rad", "rad", ANGLE_SCALE_RAD),
    ("imu_pitch_rad", "rad", ANGLE_SCALE_RAD),
    ("imu_roll_rate_radps", "rad/s", RATE_SCALE_RADPS),
    ("imu_pitch_rate_radps", "rad/s", RATE_SCALE_RADPS),
    ("target_speed_mps", "m/s", SPEED_SCALE_MPS),
    ("phase_sin", "1", 1.0),
    ("phase_cos", "1", 1.0),
)


def observation_layout(
    action_fields: Tuple[str, ...], servo_readback: bool = False
) -> List[Tuple[str, str, float]]:
    """``(name, unit, scale)`` of every observation entry, in order (see the module table)."""
    fields = list(HEAD_FIELDS)
    fields += [(f"prev_action_{name}", "1", 1.0) for name in action_fields]
    if servo_readback:
        fields += [(f"servo_{i}_rad", "rad", JOINT_SCALE_RAD) for i in range(N_SERVOS)]
    return fields


def residual_observation(
    imu_deg: np.ndarray,
    prev_imu_deg: np.ndarray,
    tick_s: float,
    target_speed_mps: np.ndarray,
    phase: np.ndarray,
    prev_action: np.ndarray,
    servo_rad: Optional[np.ndarray] = None,
) -> np.ndarray:
    """The scaled observation of a residual policy, vectorised over leading axes.

    Args:
        imu_deg: IMU (roll, pitch) as read (degrees, the registers' float32), ``(..., 2)``.
        prev_imu_deg: the (roll, pitch) read one tick before (for the rates), degrees.
        tick_s: the control period, s (> 0).
        target_speed_mps: commanded forward speed, m/s, ``(...)``.
        phase: trajectory-generator phase in cycles (any real; only its fraction counts).
        prev_action: the action sent last, ``(..., k)`` in [-1, 1].
        servo_rad: optional servo angles read back, ``(..., 12)`` rad (actuator order).

    Returns:
        float32 ``(..., 7 + k [+ 12])`` clipped to ±OBS_BOUND. A NaN reading stays NaN
        (nothing is invented for it): the actor refuses it and the loop stops.
    """
    angle = np.radians(np.asarray(imu_deg, dtype=np.float64))
    rate = (angle - np.radians(np.asarray(prev_imu_deg, dtype=np.float64))) / tick_s
    turn = 2.0 * math.pi * np.asarray(phase, dtype=np.float64)[..., None]
    speed = np.asarray(target_speed_mps, dtype=np.float64)[..., None] / SPEED_SCALE_MPS
    action = np.asarray(prev_action, dtype=np.float64)
    parts = [angle / ANGLE_SCALE_RAD, rate / RATE_SCALE_RADPS, speed, np.sin(turn), np.cos(turn)]
    parts.append(action)
    if servo_rad is not None:
        parts.append(np.asarray(servo_rad, dtype=np.float64) / JOINT_SCALE_RAD)
    leads = {part.shape[:-1] for part in parts}
    if len(leads) > 1:  # e.g. one target speed for a batch of readings
        lead = np.broadcast_shapes(*leads)
        parts = [np.broadcast_to(part, lead + part.shape[-1:]) for part in parts]
    obs = np.concatenate(parts, axis=-1)
    return np.minimum(np.maximum(obs, -OBS_BOUND), OBS_BOUND).astype(np.float32)


class WireDelay:
    """A reading reaches the driver ``ticks`` control ticks after it was taken.

    ``push(reading)`` stores this tick's reading and returns the one taken ``ticks``
    ticks ago (the ``initial`` reading until that many have been pushed): with 0 the
    reading itself.
    """

    def __init__(self, ticks: int, initial: np.ndarray) -> None:
        if isinstance(ticks, bool) or int(ticks) != ticks or ticks < 0:
            raise ValueError(f"ticks must be an integer >= 0, got {ticks!r}")
        self.ticks = int(ticks)
        start = np.array(initial, dtype=np.float64)
        self._queue: Deque[np.ndarray] = deque([start] * self.ticks)

    def push(self, reading: np.ndarray) -> np.ndarray:
        """Store ``reading``; return the reading ``ticks`` ticks old."""
        value = np.array(reading, dtype=np.float64)
        if not self.ticks:
            return value
        self._queue.append(value)
        return self._queue.popleft()
