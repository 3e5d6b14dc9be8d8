"""One way to make and save a figure (PNG, written atomically), for every part that plots.

matplotlib is imported inside the functions, so importing this module costs nothing on
the robot; the parts that plot (evaluation's report and Pareto front, identify's servo
report) all go through here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Union

from dogzilla_gait.atomic import atomic_path

PathLike = Union[str, Path]
DPI = 100


def new_figure(width_in: float, height_in: float) -> Any:
    """A matplotlib Figure (no pyplot state), constrained layout, at :data:`DPI`."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")


def save_figure(fig: Any, path: PathLike) -> Path:
    """Save as PNG through a temporary file and a rename, so no half-written PNG remains."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    p = Path(path)
    FigureCanvasAgg(fig)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return p
