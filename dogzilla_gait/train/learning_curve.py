"""A run's ``metrics.csv`` (one row per held-out evaluation) and ``learning_curve.png``."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, Dict, List

import numpy as np

from dogzilla_gait.atomic import atomic_path, write_text_atomic
from dogzilla_gait.envs import metrics


def metrics_header(speeds: List[float]) -> List[str]:
    """Columns of metrics.csv."""
    cols = ["timesteps", "sim_s", "wall_s", "score", "falls", "margin_mean_mm", "max_tilt_deg"]
    for v in speeds:
        cols += [f"speed_mps@{v:.3f}", f"rms_err_mps@{v:.3f}"]
    return cols


def metrics_row(timesteps: int, sim_s: float, wall_s: float, result: Dict[str, Any]) -> List[Any]:
    """One metrics.csv row (same order as :func:`metrics_header`)."""
    rows = result["per_speed"]
    margins = [r[metrics.MARGIN_MEAN] for r in rows if r[metrics.MARGIN_MEAN] is not None]
    out: List[Any] = [
        timesteps,
        round(sim_s, 3),
        round(wall_s, 2),
        f"{result['score']:.6f}",
        sum(r[metrics.FALLS] for r in rows),
        f"{1000 * np.mean(margins):.3f}" if margins else "",
        f"{max(r[metrics.MAX_TILT] for r in rows):.3f}",
    ]
    for r in rows:
        out += [f"{r[metrics.MEAN_SPEED]:.5f}", f"{r[metrics.SPEED_ERROR_RMS]:.5f}"]
    return out


def read_metrics(path: Path) -> List[List[str]]:
    """Rows of an existing metrics.csv, without the header (empty if none)."""
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[1:]


def write_metrics(path: Path, header: List[str], rows: List[List[Any]]) -> None:
    """Rewrite metrics.csv atomically."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    write_text_atomic(path, buf.getvalue())


def plot_learning_curve(path: Path, header: List[str], rows: List[List[Any]]) -> None:
    """learning_curve.png: evaluation score and per-speed tracking error over timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return
    data = {
        name: [float(r[i]) if r[i] != "" else math.nan for r in rows]
        for i, name in enumerate(header)
    }
    steps = data["timesteps"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.plot(steps, data["score"], marker="o")
    ax1.set_ylabel("held-out reward / cycle")
    ax1.grid(True, alpha=0.3)
    for name in header:
        if name.startswith("rms_err_mps@"):
            ax2.plot(steps, data[name], marker=".", label=f"V_ref {name.split('@')[1]} m/s")
    ax2.set_ylabel("speed rms error, m/s")
    ax2.set_xlabel("timesteps (gait cycles)")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle("PPO on DogzillaGait-v1: held-out evaluation")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
