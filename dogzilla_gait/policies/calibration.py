"""One robot's calibration file: its schema, checks, reading, writing and merges.

Every layer that turns servo angles into joint angles or foot positions takes a
:class:`Calibration` (default: the values assumed in :mod:`~dogzilla_gait.policies.kinematics`):
the kinematics, the MuJoCo model built for it, the emulator's firmware IK, deploy's stance
and limit checks. A calibration measured on a robot (``dogzilla-gait calibrate
--kinematics`` then ``dogzilla-gait fit``) changes all of them together.

The data classes live in :mod:`~dogzilla_gait.policies.calibration_data`.

The file (JSON, schema version 1) has one section per kind of calibration::

    {
      "schema_version": 1,
      "kinematics": {
        "l1_mm": 31.6, "l2_mm": 60.0, "l3_mm": 75.0,
        "shoulder": {"servo_offset_deg": 0.0, "servo_sign": 1},
        "thigh": {"servo_offset_deg": 0.0, "servo_sign": -1},
        "calf": {"servo_offset_deg": 90.0, "servo_sign": -1},
        "fit": {...}
      },
      "servos": {...}
    }

``kinematics.fit`` (optional) is what the fit reports (residuals, spread, logs, date).
Joint angle from servo angle, per joint kind: ``q_deg = servo_offset_deg + servo_sign *
servo_deg``.

``servos`` holds the servo dynamics of each joint kind (SI units; missing keys take the
model's nominal values, :data:`NOMINAL_SERVO`)::

    "servos": {
      "shoulder": {"kp": 5.59, "kv": 0.036, "damping": 0.0419, "frictionloss": 0.0172,
                   "armature": 0.00056, "delay_s": 0.04, "deadband_rad": 0.0,
                   "max_speed_radps": 10.5},
      "thigh": {...}, "calf": {...},
      "fit": {"logs": [...], "date": "...", "rmse_before_rad": 0.1, "rmse_after_rad": 0.01}
    }

``kp`` (N·m/rad) and ``kv`` (N·m·s/rad) are the position actuator's gains, ``damping``
(N·m·s/rad), ``frictionloss`` (N·m) and ``armature`` (kg·m²) the joint's; ``delay_s`` is
the command latency, ``deadband_rad`` how far the command may move before the servo
follows, ``max_speed_radps`` the slew limit of its target.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np

from dogzilla_gait.atomic import atomic_path
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.calibration_data import (
    MAX_LENGTH_MM,
    SCHEMA_VERSION,
    SECTIONS,
    SERVO_KEYS,
    SERVO_MAX,
    STANCE_MM,
    Calibration,
    Kinematics,
    PathLike,
    ServoParams,
    Servos,
    ServoZero,
)
from dogzilla_gait.policies.kinematics import (
    JOINT_NAMES,
    MOTOR_LIMIT_DEG,
    joint_angles,
    joint_to_servo,
    leg_frame_to_body,
)
from dogzilla_gait.reading import read_json_object


# ---------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------
def _bad(where: str, key: str, problem: str, fix: str) -> ConfigError:
    return ConfigError(f"{where}: {key} {problem}", fix)


def _number(value: Any, where: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _bad(where, key, f"= {value!r} is not a number", f"write {key} as a number")
    if not math.isfinite(float(value)):
        raise _bad(where, key, f"= {value!r} is not finite", f"write a finite {key}")
    return float(value)


def _keys(data: Any, allowed: Tuple[str, ...], where: str, prefix: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise _bad(where, prefix or "the document", "is not an object", "write a JSON object")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise _bad(where, key, "is not a known key", f"use only {', '.join(allowed)}")
    return data


def _servo_zero(data: Any, where: str, key: str) -> ServoZero:
    fields_ = _keys(data, ("servo_offset_deg", "servo_sign"), where, key)
    for name in ("servo_offset_deg", "servo_sign"):
        if name not in fields_:
            raise _bad(where, f"{key}.{name}", "is missing", f"give {key}.{name}")
    offset = _number(fields_["servo_offset_deg"], where, f"{key}.servo_offset_deg")
    if abs(offset) > 180.0:
        raise _bad(
            where, f"{key}.servo_offset_deg", f"= {offset} is not in [-180, 180]", "use degrees"
        )
    sign = fields_["servo_sign"]
    if isinstance(sign, bool) or sign not in (1, -1):
        raise _bad(where, f"{key}.servo_sign", f"= {sign!r} is not +1 or -1", "write 1 or -1")
    return ServoZero(offset, int(sign))


def kinematics_from_dict(data: Any, where: str = "calibration") -> Kinematics:
    """Build and check a ``kinematics`` section (missing keys take the defaults).

    Raises:
        ConfigError: an unknown key, a value that is not a number, a length that is not
            positive, a sign that is not ±1; the message names the key and ``where``.
    """
    allowed = ("l1_mm", "l2_mm", "l3_mm") + JOINT_NAMES + ("fit",)
    section = _keys(data, allowed, where, "kinematics")
    values: Dict[str, Any] = {}
    for name in ("l1_mm", "l2_mm", "l3_mm"):
        if name in section:
            length = _number(section[name], where, f"kinematics.{name}")
            if not 0.0 < length <= MAX_LENGTH_MM:
                raise _bad(
                    where,
                    f"kinematics.{name}",
                    f"= {length} mm is not a length in (0, 500]",
                    "give the segment length in millimetres",
                )
            values[name] = length
    for name in JOINT_NAMES:
        if name in section:
            values[name] = _servo_zero(section[name], where, f"kinematics.{name}")
    fit = section.get("fit")
    if fit is not None and not isinstance(fit, Mapping):
        raise _bad(where, "kinematics.fit", "is not an object", "write the fit report as an object")
    values["fit"] = dict(fit) if fit is not None else None
    return Kinematics(**values)


def servo_params_from_dict(data: Any, where: str, key: str) -> ServoParams:
    """One joint kind's servo section (missing keys: the nominal values).

    Raises:
        ConfigError: an unknown key, a value that is not a number, a negative value, a
            gain ``kp`` or speed limit that is not positive, a value beyond
            :data:`SERVO_MAX` (a unit slip); the message names the key.
    """
    section = _keys(data, SERVO_KEYS, where, key)
    values: Dict[str, float] = {}
    for name in SERVO_KEYS:
        if name not in section:
            continue
        value = _number(section[name], where, f"{key}.{name}")
        strict = name in ("kp", "max_speed_radps")
        if value < 0 or (strict and value == 0):
            raise _bad(
                where,
                f"{key}.{name}",
                f"= {value:g} is {'not positive' if strict else 'negative'}",
                f"give {name} {'> 0' if strict else '>= 0'} (SI units)",
            )
        if value > SERVO_MAX[name]:
            raise _bad(
                where,
                f"{key}.{name}",
                f"= {value:g} is above {SERVO_MAX[name]:g}",
                f"give {name} in SI units (rad, s, N·m)",
            )
        values[name] = value
    return ServoParams(**values)


def servos_from_dict(data: Any, where: str = "calibration") -> Servos:
    """Build and check a ``servos`` section (missing kinds: the nominal servo)."""
    section = _keys(data, JOINT_NAMES + ("fit",), where, "servos")
    kinds = {
        name: servo_params_from_dict(section[name], where, f"servos.{name}")
        for name in JOINT_NAMES
        if name in section
    }
    fit = section.get("fit")
    if fit is not None and not isinstance(fit, Mapping):
        raise _bad(where, "servos.fit", "is not an object", "write the fit report as an object")
    return Servos(fit=dict(fit) if fit is not None else None, **kinds)


def stance_problem(
    kin: Kinematics, stance_mm: Tuple[float, float, float] = STANCE_MM
) -> Optional[str]:
    """Why legs of this geometry and servo zero cannot stand at ``stance_mm``, or None.

    The stance (leg frame) must be within the legs' reach and its joint angles inside the
    joint ranges that MOTOR_LIMIT allows through this servo zero.
    """
    g = kin.geometry
    p = leg_frame_to_body(np.asarray(stance_mm, dtype=float), "FL", g)
    q, reachable = joint_angles(p, "FL", geometry=g, return_mask=True)
    x, y, z = stance_mm
    if not bool(reachable):
        reach = kin.l2_mm + kin.l3_mm
        low = abs(kin.l2_mm - kin.l3_mm)
        return (
            f"the stance ({x:g}, {y:g}, {z:g}) mm is out of reach of thigh {kin.l2_mm:g} mm + "
            f"calf {kin.l3_mm:g} mm (reach {low:g}-{reach:g} mm from the thigh joint)"
        )
    servo = joint_to_servo(q, kin)
    lo, hi = MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1]
    for j, name in enumerate(JOINT_NAMES):
        if not lo[j] - 1e-9 <= servo[j] <= hi[j] + 1e-9:
            return (
                f"the stance ({x:g}, {y:g}, {z:g}) mm needs the {name} servo at "
                f"{servo[j]:.1f} deg, outside MOTOR_LIMIT [{lo[j]:g}, {hi[j]:g}]"
            )
    return None


def check_stance(kin: Kinematics, where: str = "calibration") -> None:
    """Raise ConfigError when :func:`stance_problem` finds one."""
    problem = stance_problem(kin)
    if problem is not None:
        raise ConfigError(
            f"{where}: {problem}",
            "check the lengths and servo zero (or calibrate again with the robot lifted)",
        )


# ---------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------
def calibration_from_dict(doc: Any, where: str = "calibration") -> Calibration:
    """Build and check a whole calibration document (stance included).

    Raises:
        ConfigError: wrong schema version, unknown key, bad value, or a geometry that
            cannot reach the stance.
    """
    data = _keys(doc, SECTIONS, where, "")
    version = data.get("schema_version")
    if version != SCHEMA_VERSION:
        raise _bad(
            where,
            "schema_version",
            f"= {version!r} is not {SCHEMA_VERSION}",
            "write a calibration with this version of dogzilla-gait (dogzilla-gait fit)",
        )
    kin = kinematics_from_dict(data.get("kinematics", {}), where)
    check_stance(kin, where)
    servos = data.get("servos")
    return Calibration(kin, servos_from_dict(servos, where) if servos is not None else None, where)


def read_calibration_doc(path: PathLike) -> Dict[str, Any]:
    """The raw JSON document of a calibration file.

    Raises:
        ConfigError: the file is missing or not JSON.
    """
    return read_json_object(
        Path(path),
        "calibration",
        ConfigError,
        "give an existing file",
        "give a calibration file written by dogzilla-gait fit",
    )


def load_calibration(path: PathLike) -> Calibration:
    """Read and check a calibration file (see the module docstring for its schema)."""
    return calibration_from_dict(read_calibration_doc(path), str(path))


def save_calibration(path: PathLike, calibration: Calibration) -> Path:
    """Write the calibration atomically (replacing the file as a whole)."""
    p = Path(path)
    with atomic_path(p) as tmp:
        with open(tmp, "w", encoding="utf-8") as handle:
            json.dump(calibration.to_dict(), handle, indent=2)
            handle.write("\n")
    return p


def merge_kinematics(path: PathLike, kin: Kinematics) -> Calibration:
    """Write ``kin`` as the kinematics section of ``path``, keeping its other sections.

    A missing file is created. The merged document is checked before it is written.
    """
    p = Path(path)
    doc: Dict[str, Any] = {"schema_version": SCHEMA_VERSION}
    if p.exists():
        doc = read_calibration_doc(p)
        calibration_from_dict(doc, str(p))  # refuse to merge into a broken file
    doc["kinematics"] = Calibration(kin).to_dict()["kinematics"]
    merged = calibration_from_dict(doc, str(p))
    save_calibration(p, merged)
    return merged


def merge_servos(path: PathLike, servos: Servos) -> Calibration:
    """Write ``servos`` as the servo section of ``path``, keeping its other sections.

    A missing file is created; an existing one must be a valid calibration. The merged
    document is checked before it replaces the file (atomically).
    """
    p = Path(path)
    doc: Dict[str, Any] = {"schema_version": SCHEMA_VERSION}
    if p.exists():
        doc = read_calibration_doc(p)
        calibration_from_dict(doc, str(p))  # refuse to merge into a broken file
    doc["servos"] = servos.to_dict()
    merged = calibration_from_dict(doc, str(p))
    save_calibration(p, merged)
    return merged


def describe(kin: Kinematics) -> List[str]:
    """Lines for the user: lengths and the servo zero of each joint kind."""
    lines = [f"L1 {kin.l1_mm:.2f} mm, L2 {kin.l2_mm:.2f} mm, L3 {kin.l3_mm:.2f} mm"]
    for name in JOINT_NAMES:
        zero = getattr(kin, name)
        lines.append(f"{name}: offset {zero.servo_offset_deg:+.2f} deg, sign {zero.servo_sign:+d}")
    return lines
