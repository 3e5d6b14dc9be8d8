"""Steering tables: gait files of schema version 2, one gait per (vx, vy, wz) command.

Schema (version 2)::

    {
      "schema_version": 2,
      "kind": "dogzilla-gait/gait",
      "gait": "continuous", "shape": "rectangle", "phase_order": "trot",  # one per file
      "sample_period_s": 0.02,
      "model_hash": "3f2a...",
      "axes": {"vx_mps": [-0.15, 0.0, ...], "vy_mps": [...], "wz_radps": [...]},
      "rows": [                          # one per grid node, any order
        {"vx_mps": 0.1, "vy_mps": 0.0, "wz_radps": 0.0, "status": "ok",
         "x_centre_mm": 0.0, "y_centre_mm": 0.0, "zn_mm": 105.0, "zm_mm": 15.0,
         "beta": 0.6, "period_s": 0.4, "gain_vx": 1.1, "gain_vy": 1.0, "gain_wz": 1.2,
         "metrics": {...}},              # optional
        {"vx_mps": 0.3, "vy_mps": 0.1, "wz_radps": 1.5, "status": "unreachable",
         "reason": "leg FR strokes x to 41 mm, outside the leg limit"}
      ],
      "source": "...", "metadata": {...}
    }

A row's strokes are not stored: they follow from the command (module
:mod:`~dogzilla_gait.policies.steer`), scaled per axis by the row's gains (the search's
correction for what slip takes from a stroke). Between nodes the numeric fields are
interpolated (trilinear); a command in a cell with an unreachable corner is refused.
Version 1 files (forward gaits, :mod:`~dogzilla_gait.policies.gait_file`) keep loading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np

from dogzilla_gait.atomic import write_json_atomic
from dogzilla_gait.errors import ArtifactError, ParameterError
from dogzilla_gait.policies.gait import (
    GAITS,
    PHASE_ORDERS,
    SHAPES,
    GaitParams,
    LegStrokes,
    check_samples_per_cycle,
)
from dogzilla_gait.policies.gait_file import KIND, GaitFile, gait_file_from_dict
from dogzilla_gait.policies.steer import TWIST_KEYS, Twist, leg_strokes
from dogzilla_gait.reading import parse_json, read_text

TABLE_SCHEMA_VERSION = 2
# The numeric fields of a row, interpolated between nodes.
ROW_FIELDS: Tuple[str, ...] = (
    "x_centre_mm",
    "y_centre_mm",
    "zn_mm",
    "zm_mm",
    "beta",
    "period_s",
    "gain_vx",
    "gain_vy",
    "gain_wz",
)
GAIN_RANGE = (0.5, 2.0)
STATUSES = ("ok", "unreachable")
_TOP_KEYS = {
    "schema_version",
    "kind",
    "gait",
    "shape",
    "phase_order",
    "sample_period_s",
    "model_hash",
    "axes",
    "rows",
    "source",
    "metadata",
}


@dataclass(frozen=True)
class TableRow:
    """One grid node: its command and either a gait for it or why there is none."""

    command: Twist
    values: Optional[Tuple[float, ...]]  # ROW_FIELDS order; None when unreachable
    reason: str = ""
    metrics: Dict[str, Any] = field(default_factory=dict)

    @property
    def reachable(self) -> bool:
        """True when the node has a gait."""
        return self.values is not None

    def to_dict(self) -> Dict[str, Any]:
        """The row as written in the file."""
        doc: Dict[str, Any] = dict(zip(TWIST_KEYS, self.command.as_array().tolist()))
        if self.values is None:
            doc.update(status="unreachable", reason=self.reason)
        else:
            doc["status"] = "ok"
            doc.update(zip(ROW_FIELDS, self.values))
        if self.metrics:
            doc["metrics"] = self.metrics
        return doc


@dataclass(frozen=True)
class CommandTable:
    """A steering table: a regular grid of commands, one gait (or a refusal) per node.

    Attributes:
        axes: the grid's values of vx (m/s), vy (m/s) and wz (rad/s), each ascending.
        rows: every node, keyed by its indices ``(i, j, k)`` into the axes.
        gait, shape, phase_order: the categorical gait fields, one per table.
        sample_period_s: the trajectory sample period for replay, s.
    """

    axes: Tuple[Tuple[float, ...], Tuple[float, ...], Tuple[float, ...]]
    rows: Dict[Tuple[int, int, int], TableRow]
    gait: str = "continuous"
    shape: str = "rectangle"
    phase_order: str = "trot"
    sample_period_s: float = 0.02
    model_hash: Optional[str] = None
    source: str = ""
    metadata: Dict[str, Any] = field(default_factory=dict)

    # --- lookup --------------------------------------------------------------------------
    def box(self) -> Tuple[Tuple[float, float], ...]:
        """The commands the table covers: (low, high) of vx, vy and wz."""
        return tuple((axis[0], axis[-1]) for axis in self.axes)

    def check_command(self, twist: Twist) -> None:
        """Refuse a command outside the grid or in a cell with an unreachable corner.

        Raises:
            ParameterError: names the axis or the unreachable node and its reason.
        """
        self._corners(twist)

    def row_values(self, twist: Twist) -> Dict[str, float]:
        """The numeric fields at ``twist``, interpolated between its cell's corners."""
        return self._interpolated(self._corners(twist))

    @staticmethod
    def _interpolated(corners: List[Tuple[float, TableRow]]) -> Dict[str, float]:
        total = np.zeros(len(ROW_FIELDS))
        for weight, row in corners:
            assert row.values is not None  # _corners refuses unreachable corners
            total += weight * np.asarray(row.values)
        return dict(zip(ROW_FIELDS, total.tolist()))

    def gait_for(self, twist: Twist) -> Tuple[GaitParams, LegStrokes]:
        """The gait and the per-leg strokes that walk ``twist``.

        The strokes are made for the stroke twist: at a node its command times its gains,
        between nodes the same (trilinear) interpolation of the nodes' stroke twists as of
        their commands, which gives back ``twist`` itself. (A node's gain on
        an axis it does not command moves nothing there, so interpolating the gains would
        carry an arbitrary number into its neighbours; the stroke twists carry none.)

        Raises:
            ParameterError: the command is outside the table, in an unreachable cell, or
                its strokes leave the leg limit.
        """
        corners = self._corners(twist)
        values = self._interpolated(corners)
        params = self._params(values)
        gains = [ROW_FIELDS.index(k) for k in ("gain_vx", "gain_vy", "gain_wz")]
        stroke = np.zeros(3)
        for weight, row in corners:
            assert row.values is not None  # _corners refuses unreachable corners
            stroke += weight * row.command.as_array() * np.asarray(row.values)[gains]
        return params, leg_strokes(params, Twist.from_sequence(stroke.tolist()))

    def reachable_commands(self) -> List[Twist]:
        """The commands of every node that has a gait."""
        return [row.command for _, row in sorted(self.rows.items()) if row.reachable]

    def _params(self, values: Dict[str, float]) -> GaitParams:
        return GaitParams(
            xs_mm=values["x_centre_mm"],
            xg_mm=values["x_centre_mm"],
            ys_mm=values["y_centre_mm"],
            yg_mm=values["y_centre_mm"],
            zn_mm=values["zn_mm"],
            zm_mm=values["zm_mm"],
            beta=values["beta"],
            period_s=values["period_s"],
            gait=self.gait,
            shape=self.shape,
            phase_order=self.phase_order,
        )

    def _corners(self, twist: Twist) -> List[Tuple[float, TableRow]]:
        picks = []
        for name, axis, value in zip(TWIST_KEYS, self.axes, twist.as_array()):
            lo, hi = axis[0], axis[-1]
            if not lo - 1e-9 <= value <= hi + 1e-9:
                raise ParameterError(
                    f"{name} = {value:g} is outside the table's range [{lo:g}, {hi:g}]",
                    f"command {name} between {lo:g} and {hi:g}, or search a wider table",
                )
            picks.append(_bracket(axis, float(value)))
        corners = []
        for (i, wi), (j, wj), (k, wk) in _product(picks):
            weight = wi * wj * wk
            if weight <= 0.0:
                continue
            row = self.rows[(i, j, k)]
            if not row.reachable:
                raise ParameterError(
                    f"the command (vx {twist.vx_mps:g}, vy {twist.vy_mps:g}, wz "
                    f"{twist.wz_radps:g}) lies next to the node (vx {row.command.vx_mps:g}, "
                    f"vy {row.command.vy_mps:g}, wz {row.command.wz_radps:g}), which the "
                    f"search marked unreachable: {row.reason}",
                    "ask a command nearer the middle of the table",
                )
            corners.append((weight, row))
        return corners

    # --- file ----------------------------------------------------------------------------
    def to_dict(self) -> Dict[str, Any]:
        """The JSON document of this table."""
        doc: Dict[str, Any] = {
            "schema_version": TABLE_SCHEMA_VERSION,
            "kind": KIND,
            "gait": self.gait,
            "shape": self.shape,
            "phase_order": self.phase_order,
            "sample_period_s": self.sample_period_s,
            "model_hash": self.model_hash,
            "axes": {name: list(axis) for name, axis in zip(TWIST_KEYS, self.axes)},
            "rows": [row.to_dict() for _, row in sorted(self.rows.items())],
        }
        if self.source:
            doc["source"] = self.source
        if self.metadata:
            doc["metadata"] = self.metadata
        return doc


def _bracket(axis: Tuple[float, ...], value: float) -> List[Tuple[int, float]]:
    """The grid indices either side of ``value`` with their linear weights."""
    if len(axis) == 1:
        return [(0, 1.0)]
    hi = int(np.searchsorted(axis, value, side="right"))
    hi = min(max(hi, 1), len(axis) - 1)
    lo = hi - 1
    w = (value - axis[lo]) / (axis[hi] - axis[lo])
    w = min(max(w, 0.0), 1.0)
    return [(lo, 1.0 - w), (hi, w)]


def _product(picks: List[List[Tuple[int, float]]]) -> List[Tuple[Tuple[int, float], ...]]:
    return [(a, b, c) for a in picks[0] for b in picks[1] for c in picks[2]]


# ---------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------
def _finite(entry: Dict[str, Any], key: str, where: str) -> float:
    if key not in entry:
        raise ArtifactError(f"{where}: missing {key!r}", "re-run the search that wrote the table")
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ArtifactError(
            f"{where}: {key} must be a finite number, got {value!r}", "fix the file"
        )
    return float(value)


def _axes(doc: Dict[str, Any], where: str) -> Tuple[Tuple[float, ...], ...]:
    axes = doc.get("axes")
    if not isinstance(axes, dict) or sorted(axes) != sorted(TWIST_KEYS):
        raise ArtifactError(f"{where}: axes must name {', '.join(TWIST_KEYS)}", "fix the file")
    out = []
    for name in TWIST_KEYS:
        values = axes[name]
        if not isinstance(values, list) or not values:
            raise ArtifactError(f"{where}: axes.{name} must be a non-empty list", "fix the file")
        numbers = tuple(_finite({name: v}, name, f"{where}: axes") for v in values)
        if any(b <= a for a, b in zip(numbers, numbers[1:])):
            raise ArtifactError(f"{where}: axes.{name} must ascend", "sort it")
        out.append(numbers)
    return tuple(out)


def _row(
    entry: Any, axes: Tuple[Tuple[float, ...], ...], where: str
) -> Tuple[Tuple[int, int, int], TableRow]:
    if not isinstance(entry, dict):
        raise ArtifactError(f"{where}: a row must be an object", "fix the file")
    command = Twist(*(_finite(entry, key, where) for key in TWIST_KEYS))
    index = []
    for name, axis, value in zip(TWIST_KEYS, axes, command.as_array()):
        hits = [i for i, node in enumerate(axis) if abs(node - value) < 1e-9]
        if not hits:
            raise ArtifactError(f"{where}: {name} = {value:g} is not on the axes", "fix the file")
        index.append(hits[0])
    status = entry.get("status")
    allowed = set(TWIST_KEYS) | {"status", "reason", "metrics"}
    if status == "ok":
        allowed |= set(ROW_FIELDS)
    elif status != "unreachable":
        raise ArtifactError(f"{where}: status {status!r} is not one of {STATUSES}", "fix the file")
    extra = sorted(set(entry) - allowed)
    if extra:
        raise ArtifactError(f"{where}: unknown key {extra[0]!r}", "remove it")
    metrics = entry.get("metrics") or {}
    if status == "unreachable":
        return (index[0], index[1], index[2]), TableRow(
            command, None, str(entry.get("reason", "")), metrics
        )
    values = tuple(_finite(entry, key, where) for key in ROW_FIELDS)
    for key in ("gain_vx", "gain_vy", "gain_wz"):
        gain = values[ROW_FIELDS.index(key)]
        if not GAIN_RANGE[0] <= gain <= GAIN_RANGE[1]:
            raise ParameterError(
                f"{where}: {key} = {gain:g} is outside [{GAIN_RANGE[0]:g}, {GAIN_RANGE[1]:g}]",
                "re-run the search that wrote the table",
            )
    return (index[0], index[1], index[2]), TableRow(command, values, "", metrics)


def command_table_from_dict(doc: Any, where: str = "steering table") -> CommandTable:
    """Validate a parsed version-2 document and build a :class:`CommandTable`.

    Every reachable node's gait is built (its ranges checked) and streamed through the
    sample-period check; its strokes are checked against the leg limit.

    Raises:
        ArtifactError: wrong schema, unknown key, a missing node, an ill-typed field.
        ParameterError: a field or a node's strokes out of range (the node is named).
    """
    if not isinstance(doc, dict) or doc.get("schema_version") != TABLE_SCHEMA_VERSION:
        raise ArtifactError(f"{where}: not a version-2 steering table", "see docs/steering.md")
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise ArtifactError(
            f"{where}: unknown key {unknown[0]!r}", f"allowed: {', '.join(sorted(_TOP_KEYS))}"
        )
    for key, choices in (("gait", GAITS), ("shape", SHAPES), ("phase_order", PHASE_ORDERS)):
        if doc.get(key) not in choices:
            raise ArtifactError(
                f"{where}: {key} = {doc.get(key)!r} is unknown", f"use one of {choices}"
            )
    axes = _axes(doc, where)
    rows_doc = doc.get("rows")
    if not isinstance(rows_doc, list):
        raise ArtifactError(f"{where}: rows must be a list", "fix the file")
    rows: Dict[Tuple[int, int, int], TableRow] = {}
    for n, entry in enumerate(rows_doc):
        node, row = _row(entry, axes, f"{where}: rows[{n}]")
        if node in rows:
            raise ArtifactError(f"{where}: rows[{n}] repeats a node", "keep one row per node")
        rows[node] = row
    expected = len(axes[0]) * len(axes[1]) * len(axes[2])
    if len(rows) != expected:
        raise ArtifactError(
            f"{where}: {len(rows)} rows for a grid of {expected} nodes", "write every node"
        )
    sample = _finite(doc, "sample_period_s", where)
    table = CommandTable(
        axes=(axes[0], axes[1], axes[2]),
        rows=rows,
        gait=doc["gait"],
        shape=doc["shape"],
        phase_order=doc["phase_order"],
        sample_period_s=sample,
        model_hash=doc.get("model_hash"),
        source=str(doc.get("source", "")),
        metadata=doc.get("metadata") or {},
    )
    for row in rows.values():
        if row.reachable:
            c = row.command
            label = f"{where}: node (vx {c.vx_mps:g}, vy {c.vy_mps:g}, wz {c.wz_radps:g})"
            try:
                params, _ = table.gait_for(row.command)
            except ParameterError as exc:
                raise ParameterError(f"{label}: {exc.cause}", exc.fix) from None
            check_samples_per_cycle(params, sample, label)
    return table


def load_steering(path: Union[str, Path]) -> Union[GaitFile, CommandTable]:
    """Read a gait file of either version: a forward gait (1) or a steering table (2).

    Raises:
        ArtifactError: missing, not JSON, or not a gait file of a known version.
        ParameterError: a field out of range.
    """
    p = Path(path)
    text = read_text(p, "gait file", ArtifactError, "check the path")
    doc = parse_json(text, p, ArtifactError, "fix or re-export the file")
    if isinstance(doc, dict) and doc.get("schema_version") == TABLE_SCHEMA_VERSION:
        return command_table_from_dict(doc, where=str(p))
    return gait_file_from_dict(doc, where=str(p))


def save_command_table(
    path: Union[str, Path], table: CommandTable, overwrite: bool = False
) -> Path:
    """Write a steering table atomically (what is written must load)."""
    doc = table.to_dict()
    command_table_from_dict(doc, where=str(path))
    return write_json_atomic(path, doc, overwrite=overwrite)
