"""What every figure of :mod:`~dogzilla_gait.evaluation.figures` draws with: an Agg
figure without pyplot, the atomic PNG save, a filled contour, the legs' labels and colours."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence, Union

import numpy as np

from dogzilla_gait.atomic import atomic_path
from dogzilla_gait.errors import DogzillaError
from dogzilla_gait.policies.gait import GaitParams

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


PathLike = Union[str, Path]


def new_figure(width_in: float, height_in: float) -> Figure:
    """A new figure on an Agg canvas (no pyplot, no display)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise DogzillaError(
            "the figures need matplotlib, which is not installed",
            "pip install matplotlib (or the sim extra: pip install -e '.[sim]')",
        ) from None
    fig = Figure(figsize=(width_in, height_in), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: PathLike) -> Path:
    """Write the PNG through a temporary file and a rename (no half-written figure)."""
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, format="png")
    return p


def contour(
    fig: Figure,
    ax: Axes,
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    levels: Sequence[float],
    label: str,
    lines: Sequence[float] = (),
    fmt: str = "%g",
) -> None:
    from matplotlib.colors import BoundaryNorm

    norm = BoundaryNorm(list(levels), ncolors=256, extend="both")
    filled = ax.contourf(x, y, z, levels=list(levels), cmap="viridis", norm=norm, extend="both")
    fig.colorbar(filled, ax=ax, label=label)
    if lines:
        drawn = ax.contour(x, y, z, levels=list(lines), colors="white", linewidths=0.8)
        ax.clabel(drawn, fmt=fmt, fontsize=8)


def rounded(value: Any) -> float:
    return float(np.round(float(value), 6)) + 0.0  # + 0.0 turns -0.0 into 0.0


def gait_label(params: GaitParams) -> str:
    return (
        f"x {params.xs_mm:g}→{params.xg_mm:g} mm, zn {params.zn_mm:g} mm, "
        f"lift {params.zm_mm:g} mm, β = {params.beta:g}, T = {params.period_s:g} s, "
        f"{params.gait}"
    )
