"""The evaluation as text: the metrics table and one robustness sentence per speed.

The same columns head the HTML report's results table (:mod:`dogzilla_gait.evaluation.html`).
"""

from __future__ import annotations

from typing import Any, Dict, Iterator, List, Sequence, Tuple

from dogzilla_gait.envs import metrics
from dogzilla_gait.tables import Column, format_table

METRIC_COLUMNS: Tuple[Column, ...] = (
    Column("target m/s", metrics.TARGET_SPEED, "{:.3f}"),
    Column("world", "condition", left=True),
    Column("speed m/s", metrics.MEAN_SPEED, "{:.3f}"),
    Column("kinem. m/s", metrics.KINEMATIC_SPEED, "{:.3f}"),
    Column("rms err m/s", metrics.SPEED_ERROR_RMS, "{:.3f}"),
    Column("margin mm", metrics.MARGIN_MEAN, "{:.1f}", 1000.0),
    Column("min mm", metrics.MARGIN_MIN, "{:.1f}", 1000.0),
    Column("tilt deg", metrics.MAX_TILT, "{:.1f}"),
    Column("slip mm", metrics.CONTACT_SLIP, "{:.1f}"),
    Column("CoT", metrics.COST_OF_TRANSPORT, "{:.2f}"),
    Column("falls", metrics.FALLS),
    Column("episodes", metrics.EPISODES),
)


def format_metrics(rows: Sequence[Dict[str, Any]]) -> str:
    """The metrics as a text table, one line per (speed, world)."""
    return format_table(rows, METRIC_COLUMNS)


def randomised_rows(report: Dict[str, Any]) -> Iterator[Tuple[Dict[str, Any], Dict[str, Any]]]:
    """``(row, robustness)`` of every speed that was also evaluated in randomised worlds."""
    for r in report.get("per_speed", [report]):
        if r.get("robustness"):
            yield r, r["robustness"]


def robustness_lines(report: Dict[str, Any]) -> List[str]:
    """One sentence per speed: how much speed and margin the randomised worlds kept."""
    lines = []
    for r, rob in randomised_rows(report):
        nominal = r["nominal"]
        speed = f"{r[metrics.MEAN_SPEED]:.3f} vs {nominal[metrics.MEAN_SPEED]:.3f} m/s nominal" + (
            "" if rob["speed_kept"] is None else f" ({rob['speed_kept'] * 100:.0f} % kept)"
        )
        margin_n = nominal[metrics.MARGIN_MEAN]
        margin_r = r[metrics.MARGIN_MEAN]
        if margin_n is None or margin_r is None:
            margin = "margin n/a"
        else:
            margin = f"margin {margin_r * 1000:.1f} vs {margin_n * 1000:.1f} mm nominal"
            if rob["margin_kept"] is not None:
                margin += f" ({rob['margin_kept'] * 100:.0f} % kept)"
            else:
                margin += " (no ratio: the nominal margin is not positive)"
        lines.append(
            f"randomised at {r[metrics.TARGET_SPEED]:.3f} m/s: speed {speed}, {margin}; "
            f"falls {rob['falls']}/{rob['episodes']}"
        )
    return lines
