"""The evaluation as text: the metrics table and one robustness sentence per speed.

The same columns head the HTML report's results table (:mod:`dogzilla_gait.evaluation.html`).
"""

from __future__ import annotations

from typing import Any, Dict, List, Sequence, Tuple

from dogzilla_gait.tables import Column, format_table

METRIC_COLUMNS: Tuple[Column, ...] = (
    Column("target m/s", "target_speed_mps", "{:.3f}"),
    Column("world", "condition", left=True),
    Column("speed m/s", "mean_speed_mps", "{:.3f}"),
    Column("kinem. m/s", "kinematic_speed_mps", "{:.3f}"),
    Column("rms err m/s", "speed_error_rms_mps", "{:.3f}"),
    Column("margin mm", "stability_margin_mean_m", "{:.1f}", 1000.0),
    Column("min mm", "stability_margin_min_m", "{:.1f}", 1000.0),
    Column("tilt deg", "max_tilt_deg", "{:.1f}"),
    Column("slip mm", "foot_slip_mm", "{:.1f}"),
    Column("CoT", "cost_of_transport", "{:.2f}"),
    Column("falls", "falls"),
    Column("episodes", "episodes"),
)


def format_metrics(rows: Sequence[Dict[str, Any]]) -> str:
    """The metrics as a text table, one line per (speed, world)."""
    return format_table(rows, METRIC_COLUMNS)


def robustness_lines(report: Dict[str, Any]) -> List[str]:
    """One sentence per speed: how much speed and margin the randomised worlds kept."""
    lines = []
    for r in report.get("per_speed", [report]):
        rob = r.get("robustness")
        if not rob:
            continue
        nominal = r["nominal"]
        speed = f"{r['mean_speed_mps']:.3f} vs {nominal['mean_speed_mps']:.3f} m/s nominal" + (
            "" if rob["speed_kept"] is None else f" ({rob['speed_kept'] * 100:.0f} % kept)"
        )
        margin_n = nominal["stability_margin_mean_m"]
        margin_r = r["stability_margin_mean_m"]
        if margin_n is None or margin_r is None:
            margin = "margin n/a"
        else:
            margin = f"margin {margin_r * 1000:.1f} vs {margin_n * 1000:.1f} mm nominal"
            if rob["margin_kept"] is not None:
                margin += f" ({rob['margin_kept'] * 100:.0f} % kept)"
            else:
                margin += " (no ratio: the nominal margin is not positive)"
        lines.append(
            f"randomised at {r['target_speed_mps']:.3f} m/s: speed {speed}, {margin}; "
            f"falls {rob['falls']}/{rob['episodes']}"
        )
    return lines
