"""``report.html``: the evaluation as plain data, rendered by the page template.

The page itself is ``templates/report.html`` (Jinja2, autoescaping on): markup lives there,
this module only turns an :class:`~dogzilla_gait.evaluation.report.Evaluation` into the
numbers and names the page shows, formatted as text.
"""

from __future__ import annotations

import datetime as _dt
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
)
from dogzilla_gait.evaluation.tables import METRIC_COLUMNS, randomised_rows
from dogzilla_gait.evaluation.trace import EpisodeTrace
from dogzilla_gait.policies.gait import PARAM_RANGES
from dogzilla_gait.tables import MISSING

TEMPLATE_DIR = Path(__file__).resolve().parent / "templates"
TEMPLATE_NAME = "report.html"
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
