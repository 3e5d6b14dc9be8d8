"""The thesis' design figures, redrawn from this package's functions (``dogzilla-gait analyze``).

One module per group of figures (:mod:`.workspace`, :mod:`.design`, :mod:`.cycle`; their
drawing helpers in :mod:`._draw`) and one function per figure; each writes a PNG and
returns the numbers behind it (JSON-ready), which :func:`write_all` gathers into the
summary. The numbers come from the library
(:mod:`~dogzilla_gait.policies.kinematics`, :mod:`~dogzilla_gait.policies.gait_theory`,
:mod:`~dogzilla_gait.policies.gait`), so a figure shows what the code computes.

matplotlib is imported inside the functions and drawn on an Agg canvas without pyplot (no
global state, no display), so this module imports on the robot, which has no matplotlib.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict

from dogzilla_gait.evaluation.figures._draw import PathLike
from dogzilla_gait.evaluation.figures.cycle import (
    foot_trajectory_figure,
    gait_diagram_figure,
    stability_figure,
)
from dogzilla_gait.evaluation.figures.design import (
    period_continuous_figure,
    period_discontinuous_figure,
    speed_comparison_figure,
    speed_continuous_figure,
    speed_discontinuous_figure,
)
from dogzilla_gait.evaluation.figures.workspace import workspace_figure
from dogzilla_gait.policies.gait_file import GaitFile

FIGURES: Dict[str, str] = {
    "workspace": "fig10_workspace.png",
    "stability": "fig13_stability.png",
    "period_discontinuous": "fig14_period_discontinuous.png",
    "period_continuous": "fig15_period_continuous.png",
    "speed_continuous": "fig16_speed_continuous.png",
    "speed_discontinuous": "fig17_speed_discontinuous.png",
    "speed_comparison": "fig18_speed_comparison.png",
    "foot_trajectory": "fig20_foot_trajectory.png",
    "gait_diagram": "fig21_gait_diagram.png",
}


def write_all(
    out_dir: PathLike, gait: GaitFile, n_workspace: int = 20000, seed: int = 0
) -> Dict[str, Any]:
    """Write every figure into ``out_dir`` (which must exist) and return their numbers.

    Args:
        out_dir: directory of the PNGs.
        gait: its parameters draw figs. 20-21 and the margins (their step height and
            stroke also set h and Rx of figs. 14-15), at its sample period (the thesis'
            0.034 s).
        n_workspace: joint-angle samples of fig. 10.
        seed: random seed of fig. 10.

    Returns:
        ``{"figures": {name: file name}, name: numbers, ...}``.
    """
    params, sample_period_s = gait.params, gait.sample_period_s
    out = Path(out_dir)
    h_m = params.zm_mm / 1000.0
    stroke_m = params.stroke_mm / 1000.0
    summary: Dict[str, Any] = {"figures": dict(FIGURES)}
    summary["workspace"] = workspace_figure(out / FIGURES["workspace"], n_workspace, seed)
    summary["stability"] = stability_figure(out / FIGURES["stability"], params, sample_period_s)
    summary["period_discontinuous"] = period_discontinuous_figure(
        out / FIGURES["period_discontinuous"], h_m, stroke_m
    )
    summary["period_continuous"] = period_continuous_figure(
        out / FIGURES["period_continuous"], h_m, stroke_m
    )
    summary["speed_continuous"] = speed_continuous_figure(out / FIGURES["speed_continuous"])
    summary["speed_discontinuous"] = speed_discontinuous_figure(
        out / FIGURES["speed_discontinuous"]
    )
    summary["speed_comparison"] = speed_comparison_figure(out / FIGURES["speed_comparison"])
    summary["foot_trajectory"] = foot_trajectory_figure(
        out / FIGURES["foot_trajectory"], params, sample_period_s
    )
    summary["gait_diagram"] = gait_diagram_figure(out / FIGURES["gait_diagram"], params)
    return summary
