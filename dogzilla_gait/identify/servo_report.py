"""The report of a servo fit: measured and simulated read-backs per joint kind (PNG).

One figure per joint kind: for every held-out segment (left to right), the front-left
leg's read-backs as the robot reported them, the nominal model's and the fitted model's
replay of the same commands (each session replayed in one piece, both rounded to the
read-back's byte), and the commands.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Union

import numpy as np

from dogzilla_gait.atomic import atomic_path
from dogzilla_gait.envs import constants as consts
from dogzilla_gait.figures_io import new_figure as _figure
from dogzilla_gait.figures_io import save_figure as _save
from dogzilla_gait.identify.servo_logs import ServoLogs
from dogzilla_gait.identify.servo_replay import Replay, replay_windows, servo_overrides
from dogzilla_gait.identify.servos import ServoFit
from dogzilla_gait.policies.calibration_data import Servos
from dogzilla_gait.policies.kinematics import JOINT_NAMES

PathLike = Union[str, Path]
LEG = "FL"


def write_report(folder: PathLike, fit: ServoFit, logs: ServoLogs, replay: Replay) -> List[Path]:
    """Write ``servo_<kind>.png`` for each joint kind and ``fit.json`` into ``folder``."""
    out = Path(folder)
    params = [servo_overrides(Servos()), servo_overrides(fit.servos)]
    replay.set_candidates(params)
    every = replay_windows(replay, params, logs.windows)
    pairs = [(w, s) for w, s in zip(logs.windows, every) if w.segment in fit.held_out]
    held = [w for w, _ in pairs]
    sims = [s for _, s in pairs]
    out.mkdir(parents=True, exist_ok=True)
    written = []
    leg = consts.LEG_NAMES.index(LEG)
    for j, name in enumerate(JOINT_NAMES):
        column = leg * consts.JOINTS_PER_LEG + j
        fig = _figure(3.2 * len(held) + 1.0, 3.0)
        axes = fig.subplots(1, len(held), squeeze=False)[0]
        for ax, w, sim in zip(axes, held, sims):
            t = w.read_t - w.t0
            ax.step(w.cmd_t - w.t0, w.cmd_q[:, column], where="post", color="0.6", lw=0.8,
                    label="command")  # fmt: skip
            ax.plot(t, w.read_q[:, column], ".", ms=2, color="k", label="robot read-back")
            ax.plot(t, sim[0, :, column], color="#d62728", lw=1.0, label="nominal model")
            ax.plot(t, sim[1, :, column], color="#1f77b4", lw=1.0, label="fitted model")
            ax.set_title(f"{LEG} {name}, held-out segment {w.segment} ({w.kind})", fontsize=8)
            ax.set_xlabel("time in segment (s)")
            ax.set_ylabel("joint angle (rad)")
        axes[0].legend(fontsize=7, loc="best")
        written.append(_save(fig, out / f"servo_{name}.png"))
    summary: Dict[str, Any] = {
        "servos": fit.servos.to_dict(),
        "rmse_before_rad": fit.rmse_before_rad,
        "rmse_after_rad": fit.rmse_after_rad,
        "held_out_segments": fit.held_out,
        "spread": fit.spread,
        "per_segment_rmse_rad": {
            str(w.segment): {
                "nominal": float(np.sqrt(np.mean((s[0] - w.read_q) ** 2))),
                "fitted": float(np.sqrt(np.mean((s[1] - w.read_q) ** 2))),
            }
            for w, s in zip(held, sims)
        },
    }
    path = out / "fit.json"
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    written.append(path)
    return written
