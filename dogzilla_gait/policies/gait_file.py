"""Gait files: the plain-JSON parameter sets that evaluation reads and deploy replays.

Schema (version 1)::

    {
      "schema_version": 1,
      "kind": "dogzilla-gait/gait",
      "xs_mm": -35.0, "xg_mm": 35.0, "ys_mm": 0.0, "yg_mm": 0.0,
      "zn_mm": 105.0, "zm_mm": 15.0, "beta": 0.75, "period_s": 4.0,
      "gait": "continuous", "shape": "rectangle", "phase_order": "walk",
      "sample_period_s": 0.034,
      "target_speed_mps": 0.1,            # optional: the speed these parameters are for
      "model_hash": "3f2a...",            # hash of the MuJoCo model they were tuned on
      "source": "free text",              # optional
      "per_speed": [                      # optional gait table, one entry per target speed
        {"target_speed_mps": 0.05, "xs_mm": ..., ...}
      ],
      "metadata": {...}                   # optional, free-form (run, seed, metrics)
    }

The top-level parameters are the default gait (the first speed of a table). Never a
pickle: a file is data a human can read and the robot can check.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple, Union

from dogzilla_gait.atomic import write_json_atomic
from dogzilla_gait.errors import ArtifactError, ParameterError
from dogzilla_gait.policies.gait import GaitParams, check_samples_per_cycle
from dogzilla_gait.reading import parse_json, read_text

SCHEMA_VERSION = 1
KIND = "dogzilla-gait/gait"
DEFAULT_SAMPLE_PERIOD_S = 0.034  # thesis listing 10
PARAM_KEYS: Tuple[str, ...] = tuple(GaitParams().to_dict())
_TOP_KEYS = {
    "schema_version",
    "kind",
    "sample_period_s",
    "target_speed_mps",
    "model_hash",
    "source",
    "per_speed",
    "metadata",
}
# Target speeds a gait file may carry, m/s, and the env's V_ref range: forward only, and
# 0.5 m/s is more than twice what an S1 reaches (dogzilla-s1.md).
TARGET_SPEED_RANGE_MPS = (0.0, 0.5)
# The robot model file (MuJoCo Menagerie layout: dogzilla.xml beside scene.xml). Named here,
# in the lowest layer, because the robot hashes it without MuJoCo; envs.model reads it too.
MODEL_XML = Path(__file__).resolve().parents[1] / "envs" / "assets" / "dogzilla" / "dogzilla.xml"
# The gaits that ship with the package (the thesis baseline, the fast table); the checkout's
# configs/gaits/ links to them, so configs and commands name them as configs/gaits/NAME.
SHIPPED_GAITS = Path(__file__).resolve().parent / "gaits"
SHIPPED_PREFIX = ("configs", "gaits")


def resolve_gait_path(path: Union[str, Path]) -> Path:
    """``path`` if it exists, else the shipped gait it names (``configs/gaits/NAME.json``).

    An installed package has no checkout: a config's ``configs/gaits/fast.json`` is then
    found in the package. A path that is neither comes back unchanged, so the reader's
    own "cannot read" error names what was asked for.
    """
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    if p.parts[:-1] in (SHIPPED_PREFIX, ()) and (SHIPPED_GAITS / p.name).is_file():
        return SHIPPED_GAITS / p.name
    return p


def model_hash(path: Union[str, Path] = MODEL_XML, calibration: Any = None) -> str:
    """Short SHA-256 of the robot model file and the calibration it is built for.

    No MuJoCo needed, so it works on the robot. The calibration (a
    :class:`~dogzilla_gait.policies.calibration_data.Calibration`) enters through what it
    changes in the model: its kinematics and servo numbers (not the fit's provenance), as
    canonical JSON. Without one, or with the defaults throughout, the hash is the file's
    alone, so gait files tuned on the nominal model keep their hash. A path (the env's
    ``calibration`` keyword, a config's ``env.calibration``) is loaded first.
    """
    if isinstance(calibration, (str, Path)):
        from dogzilla_gait.policies.calibration import load_calibration

        calibration = load_calibration(calibration)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ArtifactError(
            f"cannot read the robot model {path}: {exc.strerror}",
            "reinstall dogzilla-gait (the model ships with the package)",
        ) from None
    digest = hashlib.sha256(data)
    if calibration is not None:
        doc = calibration.to_dict()
        doc.get("kinematics", {}).pop("fit", None)
        servos = doc.get("servos")
        if servos is not None:
            servos.pop("fit", None)
        nominal = calibration.kinematics.is_default() and (
            calibration.servos is None or calibration.servos.is_nominal()
        )
        if not nominal:
            digest.update(json.dumps(doc, sort_keys=True).encode("utf-8"))
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class GaitFile:
    """The contents of a gait file.

    Attributes:
        params: the default gait.
        model_hash: hash of the model the gait was tuned on (None if unknown).
        sample_period_s: trajectory sample period for replay, s.
        target_speed_mps: the speed ``params`` are for, m/s (None if not tuned for one).
        per_speed: ``((speed_mps, params), ...)`` sorted by speed; empty for a single gait.
        source: where the gait came from.
        metadata: free-form extras (run directory, seed, metrics).
    """

    params: GaitParams
    model_hash: Optional[str] = None
    sample_period_s: float = DEFAULT_SAMPLE_PERIOD_S
    target_speed_mps: Optional[float] = None
    per_speed: Tuple[Tuple[float, GaitParams], ...] = ()
    source: str = ""
    metadata: Dict[str, Any] = field(default_factory=dict)

    @property
    def speeds(self) -> List[float]:
        """Target speeds of the table (m/s); the single target speed if there is no table."""
        if self.per_speed:
            return [speed for speed, _ in self.per_speed]
        return [] if self.target_speed_mps is None else [self.target_speed_mps]

    def params_for_speed(self, speed_mps: Optional[float]) -> GaitParams:
        """The parameters tuned for the nearest target speed (the default gait if None)."""
        if speed_mps is None or not self.per_speed:
            return self.params
        return self.nearest_row(speed_mps)[1]

    def nearest_row(self, speed_mps: float) -> Tuple[float, GaitParams]:
        """The ``per_speed`` row (target speed, parameters) nearest ``speed_mps``."""
        if not self.per_speed:
            raise ArtifactError("the gait file has no per_speed table", "export it from a run")
        return min(self.per_speed, key=lambda item: abs(item[0] - speed_mps))

    def to_dict(self) -> Dict[str, Any]:
        """The JSON document of this gait file."""
        doc: Dict[str, Any] = {"schema_version": SCHEMA_VERSION, "kind": KIND}
        doc.update(self.params.to_dict())
        doc["sample_period_s"] = self.sample_period_s
        if self.target_speed_mps is not None:
            doc["target_speed_mps"] = self.target_speed_mps
        doc["model_hash"] = self.model_hash
        if self.source:
            doc["source"] = self.source
        if self.per_speed:
            doc["per_speed"] = [
                dict({"target_speed_mps": speed}, **params.to_dict())
                for speed, params in self.per_speed
            ]
        if self.metadata:
            doc["metadata"] = self.metadata
        return doc


def _number(doc: Dict[str, Any], key: str, where: str) -> float:
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ArtifactError(f"{where}: {key} must be a number, got {value!r}", "fix the file")
    return float(value)


def _target_speed(doc: Dict[str, Any], where: str) -> float:
    value = _number(doc, "target_speed_mps", where)
    lo, hi = TARGET_SPEED_RANGE_MPS
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ParameterError(
            f"{where}: target_speed_mps = {value} is outside [{lo:g}, {hi:g}] m/s",
            f"give the forward speed the parameters were tuned for, {lo:g} to {hi:g} m/s",
        )
    return value


def _params(doc: Dict[str, Any], where: str) -> GaitParams:
    missing = [key for key in ("xs_mm", "xg_mm", "zm_mm", "beta", "period_s") if key not in doc]
    if missing:
        raise ArtifactError(
            f"{where}: missing gait parameter {missing[0]!r}",
            f"a gait needs {', '.join(PARAM_KEYS)}"
            " (ys_mm, yg_mm, zn_mm, gait, shape, phase_order optional)",
        )
    try:
        return GaitParams.from_dict({key: doc[key] for key in PARAM_KEYS if key in doc})
    except (ParameterError, TypeError) as exc:
        cause = getattr(exc, "cause", str(exc))
        fix = getattr(exc, "fix", "")
        raise ParameterError(f"{where}: {cause}", fix) from None


def _check_kind(doc: Dict[str, Any], where: str) -> None:
    """Refuse a document of another schema version or kind, saying what it is."""
    version = doc.get("schema_version")
    if version == 2:  # policies.command_table.TABLE_SCHEMA_VERSION
        raise ArtifactError(
            f"{where}: is a steering table (schema_version 2); this reads a forward gait "
            "(version 1)",
            "steer with deploy GAIT --vx --vy --yaw-rate or drive, or pass a version-1 gait",
        )
    if version != SCHEMA_VERSION:
        raise ArtifactError(
            f"{where}: schema_version {version!r} is not supported (expected {SCHEMA_VERSION})",
            "re-export the gait with this version of dogzilla-gait",
        )
    # Another artifact of this project (a run summary, a config) may carry the same schema
    # version; its kind tells it apart. A file without a kind is taken as a gait.
    if doc.get("kind", KIND) != KIND:
        raise ArtifactError(
            f"{where}: kind {doc.get('kind')!r} is not a gait file (expected {KIND!r})",
            "pass a gait file, e.g. configs/gaits/thesis.json",
        )


def gait_file_from_dict(doc: Any, where: str = "gait file") -> GaitFile:
    """Validate a parsed JSON document and build a :class:`GaitFile`.

    Raises:
        ArtifactError: wrong schema, unknown key, missing or ill-typed field.
        ParameterError: a parameter outside its range (the field is named).
    """
    if not isinstance(doc, dict):
        raise ArtifactError(f"{where}: expected a JSON object", "see configs/gaits/thesis.json")
    _check_kind(doc, where)
    unknown = sorted(set(doc) - _TOP_KEYS - set(PARAM_KEYS))
    if unknown:
        raise ArtifactError(
            f"{where}: unknown key {unknown[0]!r}",
            f"allowed keys: {', '.join(sorted(_TOP_KEYS | set(PARAM_KEYS)))}",
        )
    params = _params(doc, where)
    table: List[Tuple[float, GaitParams]] = []
    entries = doc.get("per_speed") or []
    if not isinstance(entries, list):
        raise ArtifactError(f"{where}: per_speed must be a list", "see the schema in the docs")
    for i, entry in enumerate(entries):
        label = f"{where}: per_speed[{i}]"
        if not isinstance(entry, dict) or "target_speed_mps" not in entry:
            raise ArtifactError(f"{label} needs target_speed_mps and the parameters", "fix it")
        extra = sorted(set(entry) - set(PARAM_KEYS) - {"target_speed_mps", "metrics"})
        if extra:
            raise ArtifactError(f"{label}: unknown key {extra[0]!r}", "remove it")
        table.append((_target_speed(entry, label), _params(entry, label)))
    table.sort(key=lambda item: item[0])
    for (a, _), (b, _) in zip(table, table[1:]):
        if a == b:  # two rows for one speed: which one --speed picks would be arbitrary
            raise ArtifactError(
                f"{where}: per_speed has two rows for target_speed_mps = {a:g}",
                "keep one row per target speed",
            )
    sample_period = DEFAULT_SAMPLE_PERIOD_S
    if "sample_period_s" in doc:
        sample_period = _number(doc, "sample_period_s", where)
    if not 0.001 <= sample_period <= 1.0:
        raise ParameterError(
            f"{where}: sample_period_s = {sample_period} is outside [0.001, 1] s",
            "use the thesis' 0.034 s or the simulator's control period",
        )
    check_samples_per_cycle(params, sample_period, where)
    for speed, row in table:
        check_samples_per_cycle(row, sample_period, f"{where}: per_speed row {speed:g} m/s")
    target = None
    if doc.get("target_speed_mps") is not None:
        target = _target_speed(doc, where)
    model = doc.get("model_hash")
    if model is not None and not isinstance(model, str):
        raise ArtifactError(f"{where}: model_hash must be a string or null", "fix the file")
    metadata = doc.get("metadata") or {}
    if not isinstance(metadata, dict):
        raise ArtifactError(f"{where}: metadata must be an object", "fix the file")
    return GaitFile(
        params=params,
        model_hash=model,
        sample_period_s=sample_period,
        target_speed_mps=target,
        per_speed=tuple(table),
        source=str(doc.get("source", "")),
        metadata=metadata,
    )


def load_gait_file(path: Union[str, Path]) -> GaitFile:
    """Read and validate a gait file.

    Raises:
        ArtifactError: the file is missing, not JSON, or not a gait file.
        ParameterError: a parameter is out of range (the field is named).
    """
    p = resolve_gait_path(path)
    text = read_text(
        p,
        "gait file",
        ArtifactError,
        "check the path (configs/gaits/thesis.json is the shipped example)",
    )
    doc = parse_json(text, p, ArtifactError, "fix or re-export the file")
    return gait_file_from_dict(doc, where=str(p))


def save_gait_file(path: Union[str, Path], gait: GaitFile, overwrite: bool = False) -> Path:
    """Write a gait file atomically (refuses to replace an existing file unless asked)."""
    return write_json_atomic(path, gait.to_dict(), overwrite=overwrite)
