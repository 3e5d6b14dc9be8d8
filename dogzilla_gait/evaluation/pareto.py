"""The figure of ``dogzilla-gait pareto``: speed against cost of transport, every completed
trial coloured by its minimum stability margin, the front ringed, the reference gaits
marked and named.

The study and the reference gaits' evaluation are :mod:`dogzilla_gait.train.pareto`, the
command :mod:`dogzilla_gait.commands.pareto`. matplotlib is imported inside the functions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Union

from dogzilla_gait.envs import metrics

REFERENCE_MARKERS = ("*", "D", "P", "X", "s", "^", "v", "h")


def plot_pareto(doc: Dict[str, Any], path: Union[str, Path]) -> Path:
    """Speed against cost of transport; colour: minimum stability margin (mm).

    Every completed trial is a small dot, the front's trials are ringed in black, and
    each reference gait file has its marker, every row named (hollow grey when it would
    have been excluded as a trial).
    The cost of transport is drawn on a log axis: slow gaits spend orders of magnitude
    more energy per metre than fast ones.
    """
    from matplotlib import colormaps

    from dogzilla_gait.figures_io import new_figure as _figure
    from dogzilla_gait.figures_io import save_figure as _save
    from dogzilla_gait.train.pareto import reference_name

    cmap = colormaps["viridis"]
    norm = _margin_norm(doc)
    fig = _figure(9.0, 7.0)
    ax = fig.subplots()
    ax.set_yscale("log")
    points = _plot_trials(ax, doc, cmap, norm)
    files = list(dict.fromkeys(ref["file"] for ref in doc["references"]))
    for i, file in enumerate(files):
        marker = REFERENCE_MARKERS[i % len(REFERENCE_MARKERS)]
        refs = [ref for ref in doc["references"] if ref["file"] == file]
        _plot_references(ax, reference_name(file), refs, marker, cmap, norm)
    fig.colorbar(points, ax=ax, label="minimum stability margin, mm")
    _label_axes(ax, doc)
    return _save(fig, path)


def _margin_norm(doc: Dict[str, Any]) -> Any:
    """The colour scale: the minimum margins (mm) of the trials and the placed references."""
    from matplotlib.colors import Normalize

    placed = [r for r in doc["references"] if r["excluded"] is None]
    margins_mm = [1000.0 * row[metrics.MARGIN_MIN] for row in doc["completed"]]
    margins_mm += [1000.0 * r["objectives"][metrics.MARGIN_MIN] for r in placed]
    return Normalize(vmin=min(margins_mm), vmax=max(margins_mm))


def _plot_trials(ax: Any, doc: Dict[str, Any], cmap: Any, norm: Any) -> Any:
    """The completed trials as dots, the front's ringed in black; the front's points."""
    completed = doc["completed"]
    front_ids = {row["trial"] for row in doc["front"]}

    def column(rows: List[Dict[str, Any]], key: str, scale: float = 1.0) -> List[float]:
        return [scale * row[key] for row in rows]

    others = [row for row in completed if row["trial"] not in front_ids]
    on_front = [row for row in completed if row["trial"] in front_ids]

    def scatter(rows: List[Dict[str, Any]], **style: Any) -> Any:
        """Speed against cost of transport, coloured by the minimum margin (mm)."""
        return ax.scatter(
            column(rows, metrics.MEAN_SPEED),
            column(rows, metrics.COST_OF_TRANSPORT),
            c=column(rows, metrics.MARGIN_MIN, 1000.0),
            cmap=cmap,
            norm=norm,
            **style,
        )

    scatter(
        others, s=12, alpha=0.5, linewidths=0, label=f"scored trials, dominated ({len(others)})"
    )
    return scatter(
        on_front, s=46, edgecolors="black", linewidths=1.0, label=f"Pareto front ({len(on_front)})"
    )


def _plot_references(
    ax: Any, name: str, refs: List[Dict[str, Any]], marker: str, cmap: Any, norm: Any
) -> None:
    """One reference gait file's rows: coloured and named, hollow grey when excluded."""
    good = [ref for ref in refs if ref["excluded"] is None]
    bad = [ref for ref in refs if ref["excluded"] is not None]
    # an excluded gait that got nowhere has no cost of transport: nowhere to draw it
    drawn_bad = [ref for ref in bad if (ref["metrics"][metrics.COST_OF_TRANSPORT] or 0.0) > 0.0]
    on_front = sum(not ref["dominated_by"] for ref in good)
    ax.scatter(
        [ref["metrics"][metrics.MEAN_SPEED] for ref in good],
        [ref["metrics"][metrics.COST_OF_TRANSPORT] for ref in good],
        c=[1000.0 * ref["objectives"][metrics.MARGIN_MIN] for ref in good],
        cmap=cmap,
        norm=norm,
        marker=marker,
        s=150,
        edgecolors="red",
        linewidths=1.2,
        label=f"{name}: {on_front} on the front, {len(good) - on_front} "
        f"dominated, {len(bad)} excluded (hollow)",
    )
    ax.scatter(
        [ref["metrics"][metrics.MEAN_SPEED] for ref in drawn_bad],
        [ref["metrics"][metrics.COST_OF_TRANSPORT] for ref in drawn_bad],
        marker=marker,
        s=150,
        facecolors="none",
        edgecolors="grey",
    )
    for ref in good + drawn_bad:
        ax.annotate(
            ref["label"],
            (ref["metrics"][metrics.MEAN_SPEED], ref["metrics"][metrics.COST_OF_TRANSPORT]),
            textcoords="offset points",
            xytext=(7, 5),
            fontsize=8,
        )


def _label_axes(ax: Any, doc: Dict[str, Any]) -> None:
    """Axis labels, the title with the study's counts, grid and legend."""
    ax.set_xlabel("measured speed, m/s")
    ax.set_ylabel("cost of transport (log)")
    rollout = doc["rollout"]
    ax.set_title(
        f"Speed / cost of transport / minimum margin: {doc['trials']['completed']} gaits scored, "
        f"{doc['trials']['excluded']} excluded ({rollout['cycles']} cycles each)",
        fontsize=10,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
