"""One robot's calibration as data: the dataclasses every layer is handed (pupper style).

:class:`Calibration` holds the leg geometry and servo zero (:class:`Kinematics`) and the
servo dynamics (:class:`Servos`) of one robot; the file that stores it, its checks and its
merges are :mod:`~dogzilla_gait.policies.calibration`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, Union

import numpy as np

from dogzilla_gait.policies.kinematics import (
    DEFAULT_STANCE_Z_MM,
    JOINT_NAMES,
    L1_M,
    L2_M,
    L3_M,
    SERVO_OFFSET_DEG,
    SERVO_SIGN,
    LegGeometry,
    joint_limits_rad,
)

SCHEMA_VERSION = 1
SERVO_KEYS = (
    "kp",
    "kv",
    "damping",
    "frictionloss",
    "armature",
    "delay_s",
    "deadband_rad",
    "max_speed_radps",
)
# Upper bounds that catch a typo or a unit slip (deg for rad, ms for s), not a robot.
SERVO_MAX = {
    "kp": 100.0,
    "kv": 10.0,
    "damping": 10.0,
    "frictionloss": 5.0,
    "armature": 0.1,
    "delay_s": 1.0,
    "deadband_rad": 0.5,
    "max_speed_radps": 1000.0,
}
SECTIONS = ("schema_version", "kinematics", "servos")
MAX_LENGTH_MM = 500.0  # a segment longer than half a metre is a typo, not a DOGZILLA
STANCE_MM = (0.0, 0.0, DEFAULT_STANCE_Z_MM)  # leg frame: 105 mm below the thigh joint

PathLike = Union[str, Path]
# What to tell a user whose robot does not match the assumed servo mapping.
UNCALIBRATED_HINT = (
    "if it is standing, its servo mapping or leg geometry may differ from the assumed one: "
    "lift it onto a stand, run dogzilla-gait calibrate --kinematics --port PORT --out DIR, "
    "then dogzilla-gait fit DIR --out calibration.json, and deploy with --calibration "
    "calibration.json"
)


@dataclass(frozen=True)
class ServoZero:
    """How one joint kind's servo angle maps onto its joint angle.

    Attributes:
        servo_offset_deg: joint angle (deg) at servo angle zero.
        servo_sign: +1 or -1, the joint's direction per servo degree.
    """

    servo_offset_deg: float
    servo_sign: int


@dataclass(frozen=True)
class Kinematics:
    """Segment lengths (mm) and the servo zero of each joint kind.

    Defaults are the thesis' kinematic spec (table 9) and the mapping assumed in
    :mod:`~dogzilla_gait.policies.kinematics`. The hip spacing (body length and width)
    cannot be seen from one leg's servo angles and stays the spec's.
    """

    l1_mm: float = L1_M * 1000.0
    l2_mm: float = L2_M * 1000.0
    l3_mm: float = L3_M * 1000.0
    shoulder: ServoZero = ServoZero(float(SERVO_OFFSET_DEG[0]), int(SERVO_SIGN[0]))
    thigh: ServoZero = ServoZero(float(SERVO_OFFSET_DEG[1]), int(SERVO_SIGN[1]))
    calf: ServoZero = ServoZero(float(SERVO_OFFSET_DEG[2]), int(SERVO_SIGN[2]))
    fit: Optional[Dict[str, Any]] = field(default=None, compare=False, hash=False)

    @property
    def geometry(self) -> LegGeometry:
        """The segment lengths as the kinematics' :class:`LegGeometry` (metres)."""
        return LegGeometry(
            l1_m=self.l1_mm / 1000.0, l2_m=self.l2_mm / 1000.0, l3_m=self.l3_mm / 1000.0
        )

    @property
    def servo_offset_deg(self) -> np.ndarray:
        """Offsets (3,) in joint order (shoulder, thigh, calf), deg."""
        return np.array([z.servo_offset_deg for z in (self.shoulder, self.thigh, self.calf)])

    @property
    def servo_sign(self) -> np.ndarray:
        """Signs (3,) in joint order, as floats."""
        return np.array([float(z.servo_sign) for z in (self.shoulder, self.thigh, self.calf)])

    @property
    def joint_limits_rad(self) -> np.ndarray:
        """Joint ranges (rad, rows shoulder/thigh/calf, columns low/high): MOTOR_LIMIT mapped."""
        return joint_limits_rad(self)

    def is_default(self) -> bool:
        """True when every number equals the assumed defaults."""
        return self == DEFAULT_KINEMATICS


DEFAULT_KINEMATICS = Kinematics()


@dataclass(frozen=True)
class ServoParams:
    """One joint kind's servo dynamics (SI units; see the module docstring).

    Defaults: the model's nominal servo (``envs/assets/dogzilla/dogzilla.xml``, fitted on
    an XGO-Lite2 servo) and the env's nominal latency and speed limit.
    """

    kp: float = 5.59
    kv: float = 0.036
    damping: float = 0.0419
    frictionloss: float = 0.0172
    armature: float = 0.00056
    delay_s: float = 0.040
    deadband_rad: float = 0.0
    max_speed_radps: float = 10.5

    def to_dict(self) -> Dict[str, float]:
        """The section of one joint kind."""
        return {key: float(getattr(self, key)) for key in SERVO_KEYS}


NOMINAL_SERVO = ServoParams()


@dataclass(frozen=True)
class Servos:
    """The servo dynamics of the three joint kinds, and the fit that measured them.

    Attributes:
        shoulder, thigh, calf: each kind's parameters.
        fit: provenance and held-out quality (``rmse_before_rad``, ``rmse_after_rad``).
    """

    shoulder: ServoParams = NOMINAL_SERVO
    thigh: ServoParams = NOMINAL_SERVO
    calf: ServoParams = NOMINAL_SERVO
    fit: Optional[Dict[str, Any]] = field(default=None, compare=False, hash=False)

    def kinds(self) -> Tuple[ServoParams, ServoParams, ServoParams]:
        """The parameters in joint order (shoulder, thigh, calf)."""
        return (self.shoulder, self.thigh, self.calf)

    def per_joint(self, key: str) -> np.ndarray:
        """One parameter per joint kind, ``(3,)`` in joint order."""
        return np.array([float(getattr(p, key)) for p in self.kinds()])

    def to_dict(self) -> Dict[str, Any]:
        """The file's ``servos`` section."""
        doc: Dict[str, Any] = {name: p.to_dict() for name, p in zip(JOINT_NAMES, self.kinds())}
        if self.fit is not None:
            doc["fit"] = self.fit
        return doc

    def is_nominal(self) -> bool:
        """True when every kind has the nominal parameters."""
        return all(p == NOMINAL_SERVO for p in self.kinds())


@dataclass(frozen=True)
class Calibration:
    """Everything measured about one robot.

    Attributes:
        kinematics: leg geometry and servo zero.
        servos: the servo dynamics (None when the file has no such section: the model's
            nominal servos).
        source: the file it was read from ("" for the defaults).
    """

    kinematics: Kinematics = DEFAULT_KINEMATICS
    servos: Optional[Servos] = None
    source: str = field(default="", compare=False, hash=False)

    @property
    def geometry(self) -> LegGeometry:
        """Shortcut for ``kinematics.geometry``."""
        return self.kinematics.geometry

    @property
    def servo_offset_deg(self) -> np.ndarray:
        """Shortcut for ``kinematics.servo_offset_deg`` (a kinematics.ServoMapping)."""
        return self.kinematics.servo_offset_deg

    @property
    def servo_sign(self) -> np.ndarray:
        """Shortcut for ``kinematics.servo_sign``."""
        return self.kinematics.servo_sign

    @property
    def joint_limits_rad(self) -> np.ndarray:
        """Shortcut for ``kinematics.joint_limits_rad``."""
        return self.kinematics.joint_limits_rad

    def to_dict(self) -> Dict[str, Any]:
        """The file's JSON document."""
        k = self.kinematics
        section: Dict[str, Any] = {"l1_mm": k.l1_mm, "l2_mm": k.l2_mm, "l3_mm": k.l3_mm}
        for name in JOINT_NAMES:
            zero = getattr(k, name)
            section[name] = {
                "servo_offset_deg": zero.servo_offset_deg,
                "servo_sign": zero.servo_sign,
            }
        if k.fit is not None:
            section["fit"] = k.fit
        doc: Dict[str, Any] = {"schema_version": SCHEMA_VERSION, "kinematics": section}
        if self.servos is not None:
            doc["servos"] = self.servos.to_dict()
        return doc


DEFAULT_CALIBRATION = Calibration()


def kinematics_of(calibration: Optional[Calibration]) -> Kinematics:
    """The kinematics of ``calibration``, the defaults for None."""
    return DEFAULT_KINEMATICS if calibration is None else calibration.kinematics
