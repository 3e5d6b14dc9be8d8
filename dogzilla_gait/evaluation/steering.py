"""``evaluate --command`` and ``evaluate --path``: a steering table walked in simulation.

Each segment of the path (or the one command) is walked as whole cycles of its table
row on ``DogzillaSteer-v0``, the command set per segment; after every cycle the base pose
is taken from MuJoCo and the commanded pose integrated (an arc per segment, from where
the last segment was commanded to end). The figure draws the walked path over the
commanded one; the report folder (:func:`write_steering_report`) shows it with its numbers.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.command_table import CommandTable
from dogzilla_gait.policies.steer import Twist


def parse_command(text: str) -> Twist:
    """``VX,VY,WZ`` (m/s, m/s, rad/s) as a twist.

    Raises:
        ConfigError: not three numbers.
    """
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ConfigError(
            f"--command {text!r} is not VX,VY,WZ", "give three numbers, e.g. --command 0.1,0,0.5"
        )
    return Twist.from_sequence(values)


def walk_path(
    table: CommandTable,
    segments: Sequence[Any],
    calibration: Any = None,
    seed: int = 0,
) -> Dict[str, Any]:
    """Walk ``segments`` (each with ``twist`` and ``duration_s``) on the table's rows.

    Returns:
        ``walked`` and ``commanded`` rows ``[t_s, x_m, y_m, yaw_deg]`` (after each cycle),
        the end's position and heading errors, falls, and per segment its cycles.
    """
    from dogzilla_gait.envs.steer_cycle import commanded_pose
    from dogzilla_gait.envs.steer_env import DogzillaSteerEnv

    box = table.box()
    env = DogzillaSteerEnv(
        command=(0.0, 0.0, 0.0),
        command_vx_range_mps=box[0],
        command_vy_range_mps=box[1],
        command_wz_range_radps=box[2],
        gait=table.gait,
        shape=table.shape,
        phase_order=table.phase_order,
        control_period_s=table.sample_period_s,
        max_cycles=10**6,
        calibration=calibration,
    )
    try:
        env.reset(seed=seed)
        pose = env.sim.base_pose(env.sim.get_state(env.model, env.data))
        t, planned = 0.0, tuple(pose)
        walked: List[List[float]] = [[0.0, pose[0], pose[1], math.degrees(pose[2])]]
        commanded: List[List[float]] = [list(walked[0])]
        falls, per_segment = 0, []
        for segment in segments:
            table.check_command(segment.twist)
            env.command = segment.twist
            row = table.row_values(segment.twist)
            cycles = max(1, int(round(segment.duration_s / row["period_s"])))
            start = planned
            for k in range(cycles):
                _, _, terminated, _, info = env.step_row(row)
                falls += int(bool(info.get("fell")))
                t += row["period_s"]
                end = env.sim.base_pose(env.last_rollout["state"][-1])
                walked.append([t, end[0], end[1], math.degrees(end[2])])
                goal = commanded_pose(segment.twist, start, (k + 1) * row["period_s"])
                commanded.append([t, goal[0], goal[1], math.degrees(goal[2])])
                if terminated:
                    break
            planned = tuple(commanded[-1][1:3]) + (math.radians(commanded[-1][3]),)
            per_segment.append({"command": segment.twist.as_array().tolist(), "cycles": cycles})
            if falls:
                break
    finally:
        env.close()
    return _summary(walked, commanded, falls, per_segment)


def _summary(
    walked: List[List[float]], commanded: List[List[float]], falls: int, segments: List[Any]
) -> Dict[str, Any]:
    end_w, end_c = np.array(walked[-1]), np.array(commanded[-1])
    heading = (end_w[3] - end_c[3] + 180.0) % 360.0 - 180.0
    gaps = [math.hypot(w[1] - c[1], w[2] - c[2]) for w, c in zip(walked, commanded)]
    return {
        "walked": walked,
        "commanded": commanded,
        "end_position_error_m": float(math.hypot(*(end_w[1:3] - end_c[1:3]))),
        "end_heading_error_deg": float(heading),
        "path_error_max_m": float(max(gaps)),
        "path_error_mean_m": float(np.mean(gaps)),
        "falls": falls,
        "segments": segments,
    }


def plot_path(
    result: Dict[str, Any], out: Path, title: str = "", walked_label: str = "walked (simulated)"
) -> Path:
    """The walked path (base x, y) over the commanded one, with headings every few cycles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    walked, commanded = np.array(result["walked"]), np.array(result["commanded"])
    fig, ax = plt.subplots(figsize=(5.5, 5.0), dpi=120)
    ax.plot(commanded[:, 1], commanded[:, 2], "--", color="0.4", label="commanded")
    ax.plot(walked[:, 1], walked[:, 2], "-", color="tab:blue", label=walked_label)
    step = max(1, len(walked) // 12)
    # arrows in proportion to the path drawn, so a short walk is not hidden under them
    span = max(float(np.ptp(walked[:, 1])), float(np.ptp(walked[:, 2])), 0.25)
    for row in walked[::step]:
        yaw = math.radians(row[3])
        ax.arrow(row[1], row[2], 0.04 * span * math.cos(yaw), 0.04 * span * math.sin(yaw),
                 width=0.0025 * span, head_width=0.012 * span, head_length=0.015 * span,
                 length_includes_head=True, color="tab:blue", alpha=0.6)  # fmt: skip
    ax.plot(*walked[0, 1:3], "ko", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or (
        f"end {result['end_position_error_m']:.3f} m, {result['end_heading_error_deg']:+.1f} deg"
        " from the commanded end"
    ), fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def write_steering_report(result: Dict[str, Any], report_dir: Path, gait: str) -> Path:
    """Write ``report_dir``: ``report.html`` (the path figure and its numbers), the figure
    and ``evaluation.json``, built in a hidden sibling and renamed into place at the end
    (an old folder is replaced last). Returns the page's path."""
    import shutil

    from dogzilla_gait.atomic import write_json_atomic, write_text_atomic
    from dogzilla_gait.evaluation import outputs
    from dogzilla_gait.evaluation.html import render_steering_html
    from dogzilla_gait.evaluation.report import HTML_NAME, JSON_NAME, PATH_FIGURE

    work = outputs.make_work_dir(report_dir, None)
    try:
        plot_path(result, work / PATH_FIGURE)
        write_json_atomic(work / JSON_NAME, result, overwrite=True)
        title = f"Steering evaluation of {gait}"
        write_text_atomic(work / HTML_NAME, render_steering_html(result, PATH_FIGURE, title, gait))
        outputs.replace_dir(work, Path(report_dir))
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
    return Path(report_dir) / HTML_NAME


def run_steering_evaluation(
    gait: str,
    command: Optional[str],
    path: Optional[str],
    duration_s: float,
    out: Optional[str],
    calibration: Optional[str] = None,
    report_dir: Optional[str] = None,
) -> Tuple[Dict[str, Any], List[Path]]:
    """Load the table and the segments, walk them, write ``out`` (a PNG) and the report
    folder ``report_dir`` if given; (the result, the files written)."""
    from dogzilla_gait.deploy.steering.schedule import Segment, load_path
    from dogzilla_gait.errors import ArtifactError
    from dogzilla_gait.policies.calibration import load_calibration
    from dogzilla_gait.policies.command_table import load_steering

    table = load_steering(gait)
    if not isinstance(table, CommandTable):
        raise ArtifactError(
            f"{gait} is a forward gait (version 1): it has no steering rows",
            "evaluate it with --target-speed, or pass a steering table (configs/gaits/steer.json)",
        )
    segments = load_path(path) if path else [Segment(parse_command(str(command)), duration_s)]
    for segment in segments:
        table.check_command(segment.twist)
    cal = load_calibration(calibration) if calibration else None
    result = walk_path(table, segments, cal)
    written = []
    if out:
        written.append(plot_path(result, Path(out)))
    if report_dir:
        written.append(write_steering_report(result, Path(report_dir), gait))
    return result, written
