"""The bench robot's servo physics, pure numpy and vectorised over its 12 servos.

A hobby servo as a DC motor behind a gearbox, reflected to the output shaft (every torque
in N·m and speed in rad/s at the output):

- position loop (the servo's firmware): ``tau_des = kp·e - kd·w_out``, nothing inside
  the position deadband ``|e| < deadband_rad``;
- PWM: duty ``tau_des / (stall·V/V_nom)`` clipped to ±1, and below ``pwm_deadband`` no
  duty at all;
- motor: ``tau = stall·(V/V_nom)·(duty - w/w0)``, the torque-speed line whose stall torque
  scales with the supply and falls linearly to zero at the no-load speed ``w0``, clipped
  to the stall torque (the driver's current limit); at full duty
  ``tau = stall·(1 - w/w0)·V/V_nom``;
- supply sag: ``V = supply - sag·ΣI``, each servo's current ``I = stall_current·|tau|/stall``;
- friction (Coulomb + Stribeck + viscous, BAM's form with a Gaussian Stribeck bump): the
  most friction the gears can give at speed ``w`` is
  ``coulomb + stribeck·exp(-(w/w_s)²)`` (:func:`friction_budget`; at rest it is the
  breakaway torque, at speed it falls to the Coulomb level), plus ``viscous·w``.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

MIN_SUPPLY_FRACTION = 0.3  # a sagging supply never reads below this share of its voltage


def friction_budget(
    speed_radps: np.ndarray,
    coulomb_nm: np.ndarray,
    stribeck_nm: np.ndarray,
    stribeck_speed_radps: np.ndarray,
) -> np.ndarray:
    """Dry friction available at this speed (N·m): breakaway at rest, Coulomb at speed."""
    ratio = np.asarray(speed_radps, dtype=float) / stribeck_speed_radps
    return coulomb_nm + stribeck_nm * np.exp(-(ratio * ratio))


def motor_torque(
    duty: np.ndarray,
    speed_radps: np.ndarray,
    voltage_ratio: float,
    stall_torque_nm: np.ndarray,
    no_load_speed_radps: np.ndarray,
) -> np.ndarray:
    """Output torque of the motor at this duty (-1..1) and speed (N·m), on the supply's
    torque-speed line, clipped to ± the supply's stall torque."""
    stall = stall_torque_nm * voltage_ratio
    tau = stall * (duty - np.asarray(speed_radps, dtype=float) / no_load_speed_radps)
    return np.clip(tau, -stall, stall)


def position_duty(
    error_rad: np.ndarray,
    out_speed_radps: np.ndarray,
    voltage_ratio: float,
    kp_nm_per_rad: np.ndarray,
    kd_nms_per_rad: np.ndarray,
    deadband_rad: np.ndarray,
    pwm_deadband: np.ndarray,
    stall_torque_nm: np.ndarray,
) -> np.ndarray:
    """The duty the servo's position loop asks for (-1..1), after both deadbands."""
    wanted = kp_nm_per_rad * error_rad - kd_nms_per_rad * out_speed_radps
    wanted = np.where(np.abs(error_rad) < deadband_rad, 0.0, wanted)
    duty = np.clip(wanted / (stall_torque_nm * voltage_ratio), -1.0, 1.0)
    return np.where(np.abs(duty) < pwm_deadband, 0.0, duty)


def supply_voltage(
    supply_v: float,
    sag_ohm: float,
    torque_nm: np.ndarray,
    stall_torque_nm: np.ndarray,
    stall_current_a: np.ndarray,
) -> Tuple[float, float]:
    """The supply's voltage under this load (V) and the current drawn (A)."""
    current = float(np.sum(stall_current_a * np.abs(torque_nm) / stall_torque_nm))
    return max(supply_v - sag_ohm * current, MIN_SUPPLY_FRACTION * supply_v), current
