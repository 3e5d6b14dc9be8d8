"""The command policy's observation: the command and what the robot's wire gives, every half cycle.

``DogzillaCommand-v0`` and the robot build the observation with the same function,
:func:`command_observation`, from the same readings in the same units: the IMU roll,
pitch and yaw as the registers report them (float32 degrees, ``IMU_ROLL``, ``IMU_PITCH``,
``IMU_YAW``), read once per half cycle; the yaw read half a cycle before (the yaw rate is
their wrapped difference over the time between them, so no gyro register is needed); the
reference heading (the commanded yaw rate integrated from the heading at the start, as
deploy's heading hold keeps it, :func:`advance_reference_deg`); the gait phase the driver
keeps itself; the action it sent last; and the command latency it measured.

Layout (:func:`observation_layout`), each entry divided by its scale:

| idx | entry | unit / scale |
|---|---|---|
| 0-2 | command vx, vy, wz | m/s / 0.2, m/s / 0.1, rad/s / 1 |
| 3, 4 | IMU roll, pitch | rad / 0.5 |
| 5 | yaw rate: wrapped yaw change over the interval | rad/s / 2 |
| 6 | heading error: wrapped reference minus yaw | rad / 0.5 |
| 7, 8 | sin, cos of 2π·phase (the half cycle about to run) | 1 |
| 9 | measured command latency | s / 0.1 |
| 10.. | the previous action | 1 |
"""

from __future__ import annotations

import math
from typing import List, Sequence, Tuple

import numpy as np

OBS_BOUND = 10.0
VX_SCALE_MPS = 0.2
VY_SCALE_MPS = 0.1
WZ_SCALE_RADPS = 1.0
ANGLE_SCALE_RAD = 0.5
RATE_SCALE_RADPS = 2.0
LATENCY_SCALE_S = 0.1

# (name, unit, scale) of the fixed head of the observation, in order.
HEAD_FIELDS: Tuple[Tuple[str, str, float], ...] = (
    ("command_vx_mps", "m/s", VX_SCALE_MPS),
    ("command_vy_mps", "m/s", VY_SCALE_MPS),
    ("command_wz_radps", "rad/s", WZ_SCALE_RADPS),
    ("imu_roll_rad", "rad", ANGLE_SCALE_RAD),
    ("imu_pitch_rad", "rad", ANGLE_SCALE_RAD),
    ("yaw_rate_radps", "rad/s", RATE_SCALE_RADPS),
    ("heading_error_rad", "rad", ANGLE_SCALE_RAD),
    ("phase_sin", "1", 1.0),
    ("phase_cos", "1", 1.0),
    ("latency_s", "s", LATENCY_SCALE_S),
)


def observation_layout(action_names: Sequence[str]) -> List[Tuple[str, str, float]]:
    """``(name, unit, scale)`` of every observation entry, in order (the module table)."""
    return list(HEAD_FIELDS) + [(f"prev_action_{name}", "1", 1.0) for name in action_names]


def wrap_deg(angle_deg: float) -> float:
    """``angle_deg`` wrapped to [-180, 180) deg."""
    return float((angle_deg + 180.0) % 360.0 - 180.0)


def advance_reference_deg(reference_deg: float, wz_radps: float, dt_s: float) -> float:
    """The reference heading after ``dt_s`` of the commanded yaw rate, deg (wrapped)."""
    return wrap_deg(reference_deg + math.degrees(wz_radps * dt_s))


def command_observation(
    command: Sequence[float],
    imu_deg: Sequence[float],
    prev_yaw_deg: float,
    reference_yaw_deg: float,
    interval_s: float,
    phase: float,
    prev_action: np.ndarray,
    latency_s: float,
) -> np.ndarray:
    """The scaled observation of the command policy (module table).

    Args:
        command: (vx m/s, vy m/s, wz rad/s).
        imu_deg: the IMU (roll, pitch, yaw) as read, degrees (the registers' float32).
        prev_yaw_deg: the yaw read ``interval_s`` before, degrees.
        reference_yaw_deg: the reference heading, degrees.
        interval_s: time between the two yaw reads, s (> 0).
        phase: gait phase of the half cycle about to run, cycles (only its fraction counts).
        prev_action: the action sent last, ``(k,)`` in [-1, 1].
        latency_s: the command latency the driver measured, s.

    Returns:
        float32 ``(10 + k,)`` clipped to ±OBS_BOUND. A NaN reading stays NaN: the actor
        refuses it and the loop stops.
    """
    roll_deg, pitch_deg, yaw_deg = (float(v) for v in imu_deg)
    vx, vy, wz = (float(v) for v in command)
    rate = math.radians(wrap_deg(yaw_deg - float(prev_yaw_deg))) / float(interval_s)
    error = math.radians(wrap_deg(float(reference_yaw_deg) - yaw_deg))
    turn = 2.0 * math.pi * float(phase)
    head = [
        vx / VX_SCALE_MPS,
        vy / VY_SCALE_MPS,
        wz / WZ_SCALE_RADPS,
        math.radians(roll_deg) / ANGLE_SCALE_RAD,
        math.radians(pitch_deg) / ANGLE_SCALE_RAD,
        rate / RATE_SCALE_RADPS,
        error / ANGLE_SCALE_RAD,
        math.sin(turn),
        math.cos(turn),
        float(latency_s) / LATENCY_SCALE_S,
    ]
    obs = np.concatenate([np.array(head), np.asarray(prev_action, dtype=np.float64).reshape(-1)])
    return np.minimum(np.maximum(obs, -OBS_BOUND), OBS_BOUND).astype(np.float32)
