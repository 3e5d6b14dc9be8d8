"""``report.html``: the evaluation as plain data, rendered by the page template.

The page itself is ``templates/report.html`` (Jinja2, autoescaping on): markup lives there,
this module only turns an :class:`~dogzilla_gait.evaluation.report.Evaluation` into the
numbers and names the page shows, formatted as text. A steering evaluation (a walked path,
:func:`~dogzilla_gait.evaluation.steering.walk_path`) has its own page,
``templates/steering_report.html`` (:func:`render_steering_html`).
"""

from __future__ import annotations

import datetime as _dt
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from dogzilla_gait.envs import metrics
from dogzilla_gait.evaluation.report import (
    GIF_NAME,
    JSON_NAME,
    PARETO_FIGURE,
    RANDOMIZE_RANGES,
    VIDEO_NAME,
    Evaluation,
    current_model_hash,
)
from dogzilla_gait.evaluation.tables import METRIC_COLUMNS, randomised_rows
from dogzilla_gait.evaluation.trace import EpisodeTrace
from dogzilla_gait.policies.gait import PARAM_RANGES
from dogzilla_gait.tables import MISSING

TEMPLATE_DIR = Path(__file__).resolve().parent / "templates"
TEMPLATE_NAME = "report.html"
STEERING_TEMPLATE = "steering_report.html"
MAX_VIDEO_WIDTH_PX = 640  # wider videos are scaled down on the page


def _percent(x: Optional[float]) -> str:
    return MISSING if x is None else f"{x * 100:.0f} %"


def _range_text(name: str, low: float, high: float) -> str:
    if name == "latency_s":
        return f"latency {low * 1000:g}-{high * 1000:g} ms"
    return f"{name} {low:g}-{high:g}"


def robustness_rows(report: Dict[str, Any]) -> List[List[str]]:
    """The robustness table's cells, one row per speed evaluated in randomised worlds."""
    rows = []
    for r, rob in randomised_rows(report):
        change = rob["margin_change_m"]
        rows.append(
            [
                f"{r[metrics.TARGET_SPEED]:.3f}",
                _percent(rob["speed_kept"]),
                f"{rob['speed_change_mps']:+.3f}",
                _percent(rob["margin_kept"]),
                MISSING if change is None else f"{change * 1000:+.1f}",
                f"{rob['falls']}/{rob['episodes']}",
            ]
        )
    return rows


def params_rows(rows: Sequence[Dict[str, Any]], names: Sequence[str]) -> List[Dict[str, Any]]:
    """The parameters table: per (speed, world), each parameter (floats to 3 digits)."""
    table = []
    for r in rows:
        p = r.get("params") or {}
        cells = [f"{p[n]:.3g}" if isinstance(p.get(n), float) else p.get(n, MISSING) for n in names]
        table.append(
            {"speed": f"{r[metrics.TARGET_SPEED]:.3f}", "condition": r["condition"], "cells": cells}
        )
    return table


def trace_notes(trace: EpisodeTrace) -> str:
    """One line on a traced episode's world: latency, cycles, the draws, where it ended."""
    notes = [f"latency {trace.latency_s * 1000:.0f} ms", f"{len(trace.cycles)} cycles"]
    draws = trace.randomization
    if draws.get("foot_friction"):
        fr = draws["foot_friction"]
        notes.append(f"foot friction {min(fr):.2f}-{max(fr):.2f}")
    if draws.get("mass_scale"):
        ms = draws["mass_scale"][1:]
        notes.append(f"mass factors {min(ms):.2f}-{max(ms):.2f}")
    fell = [c.index for c in trace.cycles if c.fell]
    if fell:
        notes.append(f"episode ended in cycle {fell[0]}")
    return "; ".join(notes)


def speed_sections(evaluation: Evaluation, figures: Dict[str, List[str]]) -> List[Dict[str, Any]]:
    """Per reported speed with figures: its traced episodes' notes and its four figures."""
    sections = []
    for r in evaluation.report.get("per_speed", [evaluation.report]):
        speed = r[metrics.TARGET_SPEED]
        names = figures.get(f"{speed!r}")
        if not names:
            continue
        group = [t for t in evaluation.traces if t.target_speed_mps == speed]
        sections.append(
            {
                "speed": f"{speed:.3f}",
                "label": group[-1].label,  # the reported world's episode
                "notes": [(t.label, trace_notes(t)) for t in group],
                "figures": list(names),
            }
        )
    return sections


def pareto_section(doc: Optional[Dict[str, Any]]) -> Optional[Dict[str, Any]]:
    """The Pareto section of the page: its figure, what was searched, the front (by
    speed) and the reference gaits with their place (None without a pareto.json)."""
    if doc is None:
        return None

    def row(name: str, r: Dict[str, Any], place: str) -> List[str]:
        m = r["metrics"]
        cot = m.get(metrics.COST_OF_TRANSPORT)
        margin = m.get(metrics.MARGIN_MIN)
        return [
            name,
            r["params"]["phase_order"],
            f"{m[metrics.MEAN_SPEED]:.3f}",
            MISSING if cot is None else f"{cot:.2f}",
            MISSING if margin is None else f"{margin * 1000:.1f}",
            place,
        ]

    def place(r: Dict[str, Any]) -> str:
        if r["excluded"]:
            return "excluded: " + r["excluded"]
        return f"dominated by {len(r['dominated_by'])}" if r["dominated_by"] else "on the front"

    rows = [row(f"trial {r['trial']}", r, "on the front") for r in doc["front"]]
    rows += [row(r["label"], r, place(r)) for r in doc["references"]]
    return {
        "figure": PARETO_FIGURE,
        "study": doc["study"],
        "trials": doc["trials"],
        "cycles": doc["rollout"]["cycles"],
        "rows": rows,
    }


def page_data(
    evaluation: Evaluation,
    figures: Dict[str, List[str]],
    title: str,
    pareto: Optional[Dict[str, Any]] = None,
) -> Dict[str, Any]:
    """Everything the page shows, as strings, lists and dicts (no markup)."""
    report = evaluation.report
    settings = report.get("settings", {})
    video = None
    if evaluation.video is not None:
        width = (evaluation.video_size or (MAX_VIDEO_WIDTH_PX, 0))[0]
        video = {
            "name": VIDEO_NAME,
            "width": min(MAX_VIDEO_WIDTH_PX, width),
            "gif": GIF_NAME if evaluation.gif is not None else None,
        }
    param_names = list(PARAM_RANGES) + ["gait", "shape"]
    return {
        "title": title,
        "when": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "model_hash": report.get("model_hash") or "unknown",
        "evaluated_model_hash": report.get("evaluated_model_hash") or "unknown",
        "episodes": settings.get("episodes", "?"),
        "cycles": settings.get("cycles", "?"),
        "seed": settings.get("seed", "?"),
        "json_name": JSON_NAME,
        "metrics": {
            "columns": [{"title": c.title, "left": c.left} for c in METRIC_COLUMNS],
            "rows": [[(c.cell(r), c.left) for c in METRIC_COLUMNS] for r in evaluation.rows],
        },
        "flags": [
            {"speed": f"{r[metrics.TARGET_SPEED]:.3f}", "condition": r["condition"], "text": f}
            for r in evaluation.rows
            for f in r.get("flags", [])
        ],
        "robustness": robustness_rows(report),
        "randomization_ranges": ", ".join(
            _range_text(k, lo, hi) for k, (lo, hi) in RANDOMIZE_RANGES.items()
        ),
        "params": {"names": param_names, "rows": params_rows(evaluation.rows, param_names)},
        "video": video,
        "speeds": speed_sections(evaluation, figures),
        "pareto": pareto_section(pareto),
    }


def template_env() -> Any:
    """The Jinja2 environment of every report page: the templates folder, autoescaping on,
    an undefined name an error."""
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATE_DIR)),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def render_html(
    evaluation: Evaluation,
    figures: Dict[str, List[str]],
    title: str,
    pareto: Optional[Dict[str, Any]] = None,
) -> str:
    """The static report page: relative links only, no server, no external URL."""
    return (
        template_env()
        .get_template(TEMPLATE_NAME)
        .render(**page_data(evaluation, figures, title, pareto))
    )


def _wrap_deg(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


def _signed_text(value: float, digits: int) -> str:
    """``+0.120``; a tiny negative shows as ``+0.000``, not ``-0.000``."""
    return f"{round(value, digits) + 0.0:+.{digits}f}"


def steering_segment_rows(result: Dict[str, Any]) -> List[List[str]]:
    """The segments table of a walked path: each segment's command and cycles, and where
    it was commanded to end against where it ended (x, y in m, yaw in deg wrapped to
    [-180, 180))."""
    walked, commanded = result["walked"], result["commanded"]
    rows, end = [], 0
    for n, segment in enumerate(result["segments"]):
        end = min(end + int(segment["cycles"]), len(walked) - 1, len(commanded) - 1)
        w, c = walked[end], commanded[end]
        vx, vy, wz = segment["command"]
        rows.append(
            [
                f"{n}",
                f"{vx:g}",
                f"{vy:g}",
                f"{wz:g}",
                f"{segment['cycles']}",
                f"{_signed_text(c[1], 3)}, {_signed_text(c[2], 3)}",
                _signed_text(_wrap_deg(c[3]), 1),
                f"{_signed_text(w[1], 3)}, {_signed_text(w[2], 3)}",
                _signed_text(_wrap_deg(w[3]), 1),
                f"{math.hypot(w[1] - c[1], w[2] - c[2]):.3f}",
                _signed_text(_wrap_deg(w[3] - c[3]), 1),
            ]
        )
    return rows


def steering_page_data(
    result: Dict[str, Any], figure_name: str, title: str, gait: str
) -> Dict[str, Any]:
    """Everything the steering page shows, as strings and lists (no markup)."""
    walked = result["walked"]
    return {
        "title": title,
        "when": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "gait": gait,
        "evaluated_model_hash": current_model_hash(),
        "cycles": len(walked) - 1,
        "duration": f"{walked[-1][0]:.2f}",
        "json_name": JSON_NAME,
        "figure_name": figure_name,
        "summary": {
            "end_position": f"{result['end_position_error_m']:.3f}",
            "end_heading": f"{result['end_heading_error_deg']:+.1f}",
            "path_mean": f"{result['path_error_mean_m']:.3f}",
            "path_max": f"{result['path_error_max_m']:.3f}",
            "falls": f"{result['falls']}",
        },
        "segments": steering_segment_rows(result),
    }


def render_steering_html(result: Dict[str, Any], figure_name: str, title: str, gait: str) -> str:
    """The static page of a steering evaluation: the path figure and its numbers."""
    return (
        template_env()
        .get_template(STEERING_TEMPLATE)
        .render(**steering_page_data(result, figure_name, title, gait))
    )
