"""``evaluate RUN_DIR`` for a residual run (DogzillaResidual-v0): the policy in a held-out world.

A residual policy acts every control tick, so its report is a per-tick trace rather than
the per-cycle report of a gait: for each target speed one deterministic episode in a named
held-out disturbed world (:data:`~dogzilla_gait.envs.randomization.HELD_OUT_WORLDS`), and
the report shows the world (its values, the pushes in time, the slope against what the
IMU reads) and the policy's residuals over time, per leg and axis, with its phase-rate
change. Written to ``RUN_DIR/report/`` (``report.html``, PNGs, ``report.json``) through a
hidden sibling directory, renamed at the end: nothing half-written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from dogzilla_gait import tables
from dogzilla_gait.atomic import write_json_atomic, write_text_atomic
from dogzilla_gait.tables import Column

DEFAULT_WORLD = "uphill-pushes"  # slope, payload, slippery floor, sag, latency and pushes
TEMPLATE_NAME = "residual_report.html"


@dataclass(frozen=True)
class ResidualTrace:
    """One episode of a residual policy, tick by tick (arrays over ticks).

    Attributes:
        world_name: the held-out world.
        world: its values (:meth:`World.to_dict`).
        target_speed_mps: V_ref, m/s.
        time_s: end of each tick since the gait started, s.
        residual_mm: (ticks, 4, 3) foot residual per leg (LEGS order) and axis x, y, z, mm.
        residual_bound_mm: the bound on x, y, z, mm.
        phase_rate: (ticks,) the phase-rate change (fraction).
        imu_deg: (ticks, 2) roll and pitch the IMU reads against gravity, deg (undelayed).
        speed_mps: (ticks,) forward speed over the tick, m/s (NaN after a fall).
        tilt_deg: (ticks,) tilt from the floor normal at the tick's end, deg.
        push_times_s: (pushes,) when a push came, s.
        push_ns: (pushes, 2) its impulse, N·s.
        fell: whether the episode ended in a fall.
        tick_s: the control period, s.
    """

    world_name: str
    world: Dict[str, Any]
    target_speed_mps: float
    time_s: np.ndarray
    residual_mm: np.ndarray
    residual_bound_mm: tuple
    phase_rate: np.ndarray
    imu_deg: np.ndarray
    speed_mps: np.ndarray
    tilt_deg: np.ndarray
    push_times_s: np.ndarray
    push_ns: np.ndarray
    fell: bool
    tick_s: float

    def summary(self) -> Dict[str, Any]:
        """Plain numbers of the episode (for the table and report.json)."""
        steady = self.speed_mps[len(self.speed_mps) // 4 :]
        steady = steady[np.isfinite(steady)]
        return {
            "world": self.world_name,
            "target_speed_mps": self.target_speed_mps,
            "duration_s": float(self.time_s[-1]) if len(self.time_s) else 0.0,
            "mean_speed_mps": float(np.mean(steady)) if steady.size else None,
            "max_tilt_deg": float(np.nanmax(self.tilt_deg)) if len(self.tilt_deg) else 0.0,
            "fell": self.fell,
            "pushes": int(len(self.push_times_s)),
            "residual_rms_mm": float(np.sqrt(np.mean(self.residual_mm**2))),
            "residual_max_mm": float(np.max(np.abs(self.residual_mm))),
            "phase_rate_rms": float(np.sqrt(np.mean(self.phase_rate**2))),
        }


def record_episode(
    act: Any, env: Any, world: str, target_speed_mps: float, seed: int = 0
) -> ResidualTrace:
    """Run ``act(obs) -> action`` for one episode in ``world``; its trace."""
    obs, info = env.reset(seed=seed, options={"world": world, "target_speed_mps": target_speed_mps})
    residuals, rates, imu, speeds, tilts, times = [], [], [], [], [], []
    push_t, push_j = [], []
    fell = False
    while True:
        action = np.asarray(act(obs), dtype=np.float32).reshape(-1)
        residual, rate = env.actions.split(np.clip(action, -1.0, 1.0))
        obs, _, terminated, truncated, step = env.step(action)
        t_s = step["tick"] * env.control_period_s
        if "push_ns" in step:
            push_t.append(t_s - env.control_period_s)  # at the tick's start
            push_j.append(step["push_ns"])
        residuals.append(residual)
        rates.append(rate)
        imu.append(env.imu_deg())
        speeds.append(step.get("speed_mps", np.nan))
        tilts.append(step.get("tilt_max_deg", np.nan))
        times.append(t_s)
        if terminated or truncated:
            fell = bool(step.get("fell", False))
            break
    return ResidualTrace(
        world_name=world,
        world=info["world"],
        target_speed_mps=float(target_speed_mps),
        time_s=np.array(times),
        residual_mm=np.array(residuals),
        residual_bound_mm=tuple(env.residual_mm),
        phase_rate=np.array(rates),
        imu_deg=np.array(imu),
        speed_mps=np.array(speeds, dtype=float),
        tilt_deg=np.array(tilts, dtype=float),
        push_times_s=np.array(push_t),
        push_ns=np.array(push_j, dtype=float).reshape(-1, 2),
        fell=fell,
        tick_s=float(env.control_period_s),
    )


COLUMNS = (
    Column("V_ref m/s", "target_speed_mps", "{:.2f}"),
    Column("world", "world", left=True),
    Column("speed m/s", "mean_speed_mps", "{:.3f}"),
    Column("max tilt deg", "max_tilt_deg", "{:.1f}"),
    Column("fell", "fell"),
    Column("pushes", "pushes"),
    Column("residual rms mm", "residual_rms_mm", "{:.2f}"),
    Column("max mm", "residual_max_mm", "{:.2f}"),
    Column("phase rate rms", "phase_rate_rms", "{:.3f}"),
)


def evaluate_residual_run(
    run: Any,
    speeds: List[float],
    world: Optional[str],
    cycles: int,
    report_dir: Optional[Path],
    force: bool,
    json_path: Optional[str] = None,
) -> int:
    """Trace the run's policy at each speed in ``world`` for ``cycles`` cycles of its TG row
    (at the nominal phase rate); print a table; write the report.

    Raises:
        ConfigError: an unknown world name (before any output is made).
        ArtifactError: an output exists already (without ``force``).
    """
    import shutil

    from dogzilla_gait.envs.randomization import held_out_world
    from dogzilla_gait.evaluation import outputs
    from dogzilla_gait.evaluation.residual_figures import plot_disturbance, plot_residuals

    name = held_out_world(world or DEFAULT_WORLD).name
    outputs.check_outputs(json_path, None, report_dir, force)
    traces = []
    for v in speeds:
        probe = run.make_env()
        duration_s = cycles * probe.gait.params_for_speed(v).period_s
        probe.close()
        env = run.make_env(
            randomize=False, disturb=False, target_speed_range_mps=None, max_duration_s=duration_s
        )
        traces.append(record_episode(run.predict, env, name, v))
        env.close()
    rows = [t.summary() for t in traces]
    print(f"run {run.run_dir} ({run.which} model) in held-out world {name}, one episode per speed")
    print(tables.format_table(rows, COLUMNS))
    doc = {
        "kind": "dogzilla-gait/residual-report",
        "run_dir": str(run.run_dir),
        "world_name": name,
        "world": traces[0].world,
        "episodes": rows,
    }
    written: List[Path] = []
    if report_dir is not None:
        work = outputs.make_work_dir(report_dir, None)
        try:
            sections = []
            for i, trace in enumerate(traces):
                res = plot_residuals(trace, work / f"residuals_{i}.png")
                dist = plot_disturbance(trace, work / f"disturbance_{i}.png")
                sections.append({"row": rows[i], "residuals": res.name, "disturbance": dist.name})
            write_json_atomic(work / "report.json", doc, overwrite=True)
            write_text_atomic(work / "report.html", render_html(run, traces[0], sections))
            outputs.replace_dir(work, report_dir)
        finally:
            if work.exists():
                shutil.rmtree(work, ignore_errors=True)
        written.append(report_dir / "report.html")
    if json_path:
        written.append(write_json_atomic(json_path, doc))
    for path in written:
        print(f"wrote {path}")
    return 0


def render_html(run: Any, first: ResidualTrace, sections: List[Dict[str, Any]]) -> str:
    """The static page (template ``templates/residual_report.html``, autoescaped)."""
    from dogzilla_gait.evaluation.html import template_env
    from dogzilla_gait.evaluation.residual_figures import world_summary

    world, tick = first.world, first.tick_s
    return (
        template_env()
        .get_template(TEMPLATE_NAME)
        .render(
            title=f"Residual policy of {run.run_dir}",
            world_name=first.world_name,
            world_line=world_summary(world),
            pushes=[
                {
                    "tick": p[0],
                    "t_s": f"{p[0] * tick:.2f}",
                    "jx": f"{p[1]:+.3f}",
                    "jy": f"{p[2]:+.3f}",
                }
                for p in world["pushes"]
                if p[0] * tick <= float(first.time_s[-1])
            ],
            sections=[
                {
                    "speed": f"{s['row']['target_speed_mps']:.2f}",
                    "cells": [c.cell(s["row"]) for c in COLUMNS],
                    "residuals": s["residuals"],
                    "disturbance": s["disturbance"],
                }
                for s in sections
            ],
            headers=[c.title for c in COLUMNS],
        )
    )
