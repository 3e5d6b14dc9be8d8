"""The bench robot's spec: every number of one drawn robot, checked, from JSON or a seed.

A spec is a frozen :class:`BenchSpec`; every field has a unit in its name and a default
(the nominal robot of :data:`RANGES`' centres). A JSON object sets any subset of the
fields; ``random:SEED`` draws every field from :data:`RANGES` (uniform, per servo where a
field is per servo). Per-servo fields are 12 numbers in actuator order (LEGS order FL, FR,
RL, RR; shoulder, thigh, calf within a leg); in JSON one number stands for all twelve.

Where the ranges come from (``docs/bench-robot.md`` has the same table):

- stall torque 0.44 N·m, 0.1 s/60° (10.5 rad/s), 4.8-7.4 V: the DOGZILLA's servo data
  (Yahboom "About servo", ``/work/shared/reference/dogzilla-s1.md``); stall 0.36-0.46 N·m
  and no-load speed 9.0-11.5 rad/s around them (the XGO-mini MJCF's ±0.46 N·m and
  xgo-mjlab's fitted 10.46 rad/s inside), the spread assumed.
- position gain 3.5-8 N·m/rad (maker MJCF 1.1, xgo-mjlab fit 5.59, Gazebo 8), per-servo
  spread ±15 % assumed; damping gain 0.02-0.075 N·m·s/rad (model kv 0.036, xgo-mjlab 0.074).
- position deadband 0.006-0.018 rad around xgo-mjlab's fitted 0.0128 rad: the deadband
  alone would end a 0.08 rad step 0.78-0.93 of the way, about xgo-mjlab's measured
  0.77-0.91 small-step ratio (friction, backlash and gravity spread the bench robot's
  steps wider: docs/bench-robot.md).
- command delay 27-47 ms: xgo-mjlab's per-joint fitted delays.
- Coulomb 0.008-0.035 N·m, Stribeck 0-0.026 N·m above it, Stribeck speed 0.10-0.40 rad/s,
  rotor inertia 0.0004-0.0007 kg·m²: spanning BAM's identified servos (Rhoban/bam
  ``params/mangdang_md300_hip/m2.json``: base 0.0116 N·m, Stribeck 0, 0.40 rad/s, armature
  0.00055; ``params/feetech_sts3215_7_4V/m2.json``: 0.038, 0.026, 0.14 rad/s). Viscous
  0.005-0.03 N·m·s/rad assumed (BAM's 0.037-0.067 include the motor's electrical
  damping, which the torque-speed line adds here).
- backlash 0.005-0.026 rad (0.3-1.5°), PWM deadband 0-5 % duty, stall current 1-2 A,
  supply 6.4-7.4 V with 7.4 V nominal, sag 0.05-0.3 Ω: assumed (no data sheet gives them).
- zero offsets ±3°, geometry within a few mm of the kinematic spec (the spec and the URDF
  differ by more, dogzilla-s1.md), masses ±5 % (base) and ±10 % (legs) of the 875 g
  weighed robot's split, inertias ±20 %, COM ±5 mm, foot radius 5-7.5 mm, foot friction
  0.6-1.2, contact time constant 5-20 ms and solimp 0.85-0.95 / 0.95-0.99 / 0.5-2 mm:
  assumed.
- read-back time: the servo samples its angle 0-2 ms before the request's logged time.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Tuple

import numpy as np

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.kinematics import BODY_LENGTH_M, BODY_WIDTH_M, L1_M, L2_M, L3_M
from dogzilla_gait.reading import read_json_object

N_SERVOS = 12
RANDOM_PREFIX = "random:"
CONTROL_PERIOD_S = 0.001  # the servo loop, and the bench robot's physics step
# The model's base and the payload body (battery, Pi, boards) in dogzilla.xml, kg.
NOMINAL_BASE_MASS_KG = 0.387351848 + 0.269123817

# field -> (low, high) drawn by random:SEED. Scalars and per-servo fields alike.
RANGES: Dict[str, Tuple[float, float]] = {
    "body_length_m": (BODY_LENGTH_M - 0.004, BODY_LENGTH_M + 0.004),
    "body_width_m": (BODY_WIDTH_M - 0.002, BODY_WIDTH_M + 0.002),
    "l1_m": (L1_M - 0.0015, L1_M + 0.0015),
    "l2_m": (L2_M - 0.0025, L2_M + 0.0025),
    "l3_m": (L3_M - 0.003, L3_M + 0.003),
    "foot_radius_m": (0.005, 0.0075),
    "base_mass_kg": (0.95 * NOMINAL_BASE_MASS_KG, 1.05 * NOMINAL_BASE_MASS_KG),
    "leg_mass_scale": (0.9, 1.1),
    "inertia_scale": (0.8, 1.2),
    "com_offset_x_m": (-0.005, 0.005),
    "com_offset_y_m": (-0.003, 0.003),
    "com_offset_z_m": (-0.003, 0.003),
    "foot_friction": (0.6, 1.2),
    "contact_timeconst_s": (0.005, 0.02),
    "contact_dampratio": (0.8, 1.2),
    "contact_dmin": (0.85, 0.95),
    "contact_dmax": (0.95, 0.99),
    "contact_width_m": (0.0005, 0.002),
    "kp_nm_per_rad": (3.5, 8.0),
    "kd_nms_per_rad": (0.02, 0.075),
    "deadband_rad": (0.006, 0.018),
    "pwm_deadband": (0.0, 0.05),
    "backlash_rad": (0.005, 0.026),
    "coulomb_nm": (0.008, 0.035),
    "stribeck_nm": (0.0, 0.026),
    "stribeck_speed_radps": (0.10, 0.40),
    "viscous_nms": (0.005, 0.03),
    "rotor_inertia_kgm2": (0.0004, 0.0007),
    "stall_torque_nm": (0.36, 0.46),
    "no_load_speed_radps": (9.0, 11.5),
    "stall_current_a": (1.0, 2.0),
    "zero_offset_deg": (-3.0, 3.0),
    "command_delay_s": (0.027, 0.047),
    "supply_v": (6.4, 7.4),
    "sag_ohm": (0.05, 0.3),
}
GAIN_SPREAD = 0.15  # per-servo kp and kd: one robot-wide value, each servo within ±15 %
# Fields drawn per servo (12 values); the rest are one value per robot.
PER_SERVO = (
    "kp_nm_per_rad",
    "kd_nms_per_rad",
    "deadband_rad",
    "pwm_deadband",
    "backlash_rad",
    "coulomb_nm",
    "stribeck_nm",
    "stribeck_speed_radps",
    "viscous_nms",
    "rotor_inertia_kgm2",
    "stall_torque_nm",
    "no_load_speed_radps",
    "stall_current_a",
    "zero_offset_deg",
    "command_delay_s",
)
# field -> (lowest, highest) a spec may give, and whether the lowest is allowed itself.
LIMITS: Dict[str, Tuple[float, float, bool]] = {
    "body_length_m": (0.0, 0.3, False),
    "body_width_m": (0.0, 0.1, False),
    "l1_m": (0.0, 0.06, False),
    "l2_m": (0.0, 0.1, False),
    "l3_m": (0.0, 0.12, False),
    "foot_radius_m": (0.0, 0.02, False),
    "base_mass_kg": (0.0, 3.0, False),
    "leg_mass_scale": (0.0, 3.0, False),
    "inertia_scale": (0.0, 3.0, False),
    "com_offset_x_m": (-0.03, 0.03, True),
    "com_offset_y_m": (-0.03, 0.03, True),
    "com_offset_z_m": (-0.03, 0.03, True),
    "foot_friction": (0.0, 5.0, False),
    "contact_timeconst_s": (2 * CONTROL_PERIOD_S, 0.1, True),
    "contact_dampratio": (0.0, 5.0, False),
    "contact_dmin": (0.0, 1.0, False),
    "contact_dmax": (0.0, 1.0, False),
    "contact_width_m": (0.0, 0.01, False),
    "kp_nm_per_rad": (0.0, 100.0, False),
    "kd_nms_per_rad": (0.0, 1.0, True),
    "deadband_rad": (0.0, 0.2, True),
    "pwm_deadband": (0.0, 0.5, True),
    "backlash_rad": (0.0, 0.2, True),
    "coulomb_nm": (0.0, 0.3, True),
    "stribeck_nm": (0.0, 0.3, True),
    "stribeck_speed_radps": (0.0, 10.0, False),
    "viscous_nms": (0.0, 1.0, True),
    "rotor_inertia_kgm2": (0.0, 0.01, False),
    "stall_torque_nm": (0.0, 5.0, False),
    "no_load_speed_radps": (0.0, 100.0, False),
    "stall_current_a": (0.0, 10.0, True),
    "zero_offset_deg": (-20.0, 20.0, True),
    "command_delay_s": (0.0, 0.5, True),
    "supply_v": (0.0, 12.0, False),
    "nominal_v": (0.0, 12.0, False),
    "sag_ohm": (0.0, 5.0, True),
    "read_jitter_max_s": (0.0, 0.02, True),
}


def _servos(value: float) -> Tuple[float, ...]:
    return (float(value),) * N_SERVOS


@dataclass(frozen=True)
class BenchSpec:
    """One bench robot. Per-servo fields are tuples of 12 (actuator order).

    Geometry (the hidden geometry its firmware IK and its body share), masses and contact
    are the body's; the servo fields its servos'; ``read_jitter_max_s`` how much earlier
    than the logged time a read samples the angles; ``seed`` seeds that jitter.
    """

    seed: int = 0
    body_length_m: float = BODY_LENGTH_M
    body_width_m: float = BODY_WIDTH_M
    l1_m: float = L1_M
    l2_m: float = L2_M
    l3_m: float = L3_M
    foot_radius_m: float = 0.006
    base_mass_kg: float = NOMINAL_BASE_MASS_KG
    leg_mass_scale: float = 1.0
    inertia_scale: float = 1.0
    com_offset_x_m: float = 0.0
    com_offset_y_m: float = 0.0
    com_offset_z_m: float = 0.0
    foot_friction: float = 1.0
    contact_timeconst_s: float = 0.01
    contact_dampratio: float = 1.0
    contact_dmin: float = 0.9
    contact_dmax: float = 0.97
    contact_width_m: float = 0.001
    kp_nm_per_rad: Tuple[float, ...] = _servos(5.59)
    kd_nms_per_rad: Tuple[float, ...] = _servos(0.036)
    deadband_rad: Tuple[float, ...] = _servos(0.0128)
    pwm_deadband: Tuple[float, ...] = _servos(0.02)
    backlash_rad: Tuple[float, ...] = _servos(0.015)
    coulomb_nm: Tuple[float, ...] = _servos(0.0172)
    stribeck_nm: Tuple[float, ...] = _servos(0.013)
    stribeck_speed_radps: Tuple[float, ...] = _servos(0.25)
    viscous_nms: Tuple[float, ...] = _servos(0.01)
    rotor_inertia_kgm2: Tuple[float, ...] = _servos(0.00056)
    stall_torque_nm: Tuple[float, ...] = _servos(0.44)
    no_load_speed_radps: Tuple[float, ...] = _servos(10.5)
    stall_current_a: Tuple[float, ...] = _servos(1.5)
    zero_offset_deg: Tuple[float, ...] = _servos(0.0)
    command_delay_s: Tuple[float, ...] = _servos(0.040)
    supply_v: float = 7.4
    nominal_v: float = 7.4
    sag_ohm: float = 0.15
    read_jitter_max_s: float = 0.002

    def array(self, name: str) -> np.ndarray:
        """A per-servo field as a read-only (12,) float array."""
        out = np.array(getattr(self, name), dtype=float)
        out.setflags(write=False)
        return out

    def to_json(self) -> Dict[str, Any]:
        """The spec as a JSON object (what :func:`spec_from_mapping` reads back)."""
        doc = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in doc.items()}


FIELDS = tuple(f.name for f in dataclasses.fields(BenchSpec))


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(
            f"robot spec key {key}: {value!r} is not a number", f"give {key} a number"
        )
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(
            f"robot spec key {key}: {value!r} is not finite", f"give {key} a finite number"
        )
    return number


def _in_limits(key: str, number: float) -> float:
    low, high, low_ok = LIMITS[key]
    if number < low or (number == low and not low_ok) or number > high:
        bound = f"[{low:g}, {high:g}]" if low_ok else f"({low:g}, {high:g}]"
        raise ConfigError(
            f"robot spec key {key}: {number:g} is outside {bound}",
            f"give {key} within {bound} (docs/bench-robot.md lists each field's unit)",
        )
    return number


def _checked(key: str, value: Any) -> Any:
    """One field's value, checked: a number, or 12 for a per-servo field."""
    if key == "seed":
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError(
                f"robot spec key seed: {value!r} is not an integer >= 0",
                "give seed an integer >= 0",
            )
        return value
    if key in PER_SERVO:
        values = value if isinstance(value, (list, tuple)) else [value] * N_SERVOS
        if len(values) != N_SERVOS:
            raise ConfigError(
                f"robot spec key {key}: {len(values)} values, not {N_SERVOS}",
                f"give {key} one number or {N_SERVOS} (FL, FR, RL, RR; shoulder, thigh, calf)",
            )
        return tuple(_in_limits(key, _number(key, v)) for v in values)
    return _in_limits(key, _number(key, value))


def spec_from_mapping(doc: Mapping[str, Any], where: str = "robot spec") -> BenchSpec:
    """A :class:`BenchSpec` from a JSON object; missing fields keep their defaults.

    Raises:
        ConfigError: an unknown key, a wrong type or count, a value outside its limits.
    """
    unknown = sorted(set(doc) - set(FIELDS))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}",
            f"use only the fields of docs/bench-robot.md (e.g. {', '.join(FIELDS[1:4])}, ...)",
        )
    values = {key: _checked(key, value) for key, value in doc.items()}
    spec = BenchSpec(**values)
    if spec.contact_dmin > spec.contact_dmax:
        raise ConfigError(
            f"{where}: contact_dmin {spec.contact_dmin:g} is above"
            f" contact_dmax {spec.contact_dmax:g}",
            "give contact_dmin <= contact_dmax (MuJoCo's solimp)",
        )
    if spec.supply_v > 1.5 * spec.nominal_v:
        raise ConfigError(
            f"{where}: supply_v {spec.supply_v:g} V is far above nominal_v {spec.nominal_v:g} V",
            "give a supply within the servos' rating",
        )
    return spec


def draw_spec(seed: int) -> BenchSpec:
    """A robot drawn from :data:`RANGES` by ``seed`` (the same seed, the same robot)."""
    rng = np.random.default_rng([seed, 30])  # 30: this bench's stream, apart from others
    values: Dict[str, Any] = {"seed": int(seed)}
    for name, (low, high) in RANGES.items():
        if name in ("kp_nm_per_rad", "kd_nms_per_rad"):
            centre = rng.uniform(low, high)
            spread = rng.uniform(1 - GAIN_SPREAD, 1 + GAIN_SPREAD, N_SERVOS)
            values[name] = tuple(float(v) for v in centre * spread)
        elif name in PER_SERVO:
            values[name] = tuple(float(v) for v in rng.uniform(low, high, N_SERVOS))
        else:
            values[name] = float(rng.uniform(low, high))
    return BenchSpec(**values)


def load_spec(text: str) -> BenchSpec:
    """The robot ``--robot`` names: ``random:SEED`` or the path of a JSON spec.

    Raises:
        ConfigError: a bad seed, an unreadable or malformed file, a bad field.
    """
    if text.startswith(RANDOM_PREFIX):
        seed = text[len(RANDOM_PREFIX) :]
        if not re.fullmatch(r"\d{1,9}", seed):
            raise ConfigError(
                f"--robot {text}: the seed is not an integer >= 0", "give e.g. --robot random:7"
            )
        return draw_spec(int(seed))
    doc = read_json_object(
        text,
        "robot spec",
        ConfigError,
        "give the path of a robot spec JSON file, or random:SEED",
        "write the spec as a JSON object of fields (docs/bench-robot.md)",
    )
    return spec_from_mapping(doc, where=f"robot spec {text}")
