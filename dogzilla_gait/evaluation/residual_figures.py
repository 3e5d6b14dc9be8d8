"""Figures of a residual run's report: the policy's residuals and the world that disturbed it.

Both take a :class:`~dogzilla_gait.evaluation.residual_report.ResidualTrace` and write one
PNG through :mod:`dogzilla_gait.figures_io`. Push times are drawn as vertical lines on
every panel, so what the policy did can be read against when it was pushed.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from dogzilla_gait.figures_io import new_figure, save_figure

LEG_NAMES = ("FL", "FR", "RL", "RR")
AXIS_COLOURS = {"x": "tab:blue", "y": "tab:green", "z": "tab:red"}


def _pushes(ax: Any, trace: Any) -> None:
    for t_s in trace.push_times_s:
        ax.axvline(t_s, color="0.4", lw=0.8, ls="--")


def plot_residuals(trace: Any, path: Path) -> Path:
    """One panel per leg: the foot residual on each axis (mm, leg frame) over time, with
    its bound, and a last panel with the phase-rate change; pushes as dashed lines."""
    legs = len(LEG_NAMES)
    fig = new_figure(9.0, 1.7 * (legs + 1))
    axes = fig.subplots(legs + 1, 1, sharex=True)
    t = trace.time_s
    for i, (ax, leg) in enumerate(zip(axes, LEG_NAMES)):
        for axis, bound in zip("xyz", trace.residual_bound_mm):
            if bound <= 0:
                continue
            ax.plot(t, trace.residual_mm[:, i, "xyz".index(axis)], lw=1.0,
                    color=AXIS_COLOURS[axis], label=f"d{axis}")  # fmt: skip
        top = max(trace.residual_bound_mm)
        ax.axhline(top, color="0.7", lw=0.6)
        ax.axhline(-top, color="0.7", lw=0.6)
        _pushes(ax, trace)
        ax.set_ylabel(f"{leg} mm")
        if i == 0:
            ax.legend(loc="upper right", ncol=3, fontsize=8)
    ax = axes[-1]
    ax.plot(t, 100.0 * trace.phase_rate, color="tab:purple", lw=1.0)
    _pushes(ax, trace)
    ax.set_ylabel("phase rate %")
    ax.set_xlabel("time s")
    fig.suptitle(
        f"Residuals of the policy at {trace.target_speed_mps:.2f} m/s in {trace.world_name}"
    )
    return save_figure(fig, path)


def plot_disturbance(trace: Any, path: Path) -> Path:
    """The world over time: each push (impulse, N·s, and its heading), the IMU's roll and
    pitch against gravity with the floor's slope, the forward speed against V_ref; the
    world's fixed values in the title."""
    fig = new_figure(9.0, 7.0)
    ax_push, ax_att, ax_speed = fig.subplots(3, 1, sharex=True)
    t = trace.time_s
    if len(trace.push_times_s):
        size = np.hypot(trace.push_ns[:, 0], trace.push_ns[:, 1])
        ax_push.stem(trace.push_times_s, size, basefmt=" ")
        for t_s, (jx, jy), s in zip(trace.push_times_s, trace.push_ns, size):
            heading = math.degrees(math.atan2(jy, jx))
            ax_push.annotate(f"{heading:.0f}°", (t_s, s), fontsize=7, ha="center", va="bottom")
        ax_push.set_ylim(0, 1.3 * float(size.max()))
    else:
        ax_push.text(0.5, 0.5, "no pushes", transform=ax_push.transAxes, ha="center")
    ax_push.set_ylabel("push N·s")
    world = trace.world
    ax_att.plot(t, trace.imu_deg[:, 0], label="IMU roll", color="tab:orange", lw=1.0)
    ax_att.plot(t, trace.imu_deg[:, 1], label="IMU pitch", color="tab:blue", lw=1.0)
    ax_att.axhline(world["slope_roll_deg"], color="tab:orange", ls=":", label="floor roll")
    ax_att.axhline(
        -world["slope_pitch_deg"], color="tab:blue", ls=":", label="floor pitch (nose up < 0)"
    )
    _pushes(ax_att, trace)
    ax_att.set_ylabel("deg")
    ax_att.legend(loc="upper right", ncol=2, fontsize=8)
    ax_speed.plot(t, trace.speed_mps, color="0.3", lw=0.8, label="forward speed (tick)")
    ax_speed.axhline(trace.target_speed_mps, color="tab:green", ls="--", label="V_ref")
    _pushes(ax_speed, trace)
    ax_speed.set_ylabel("m/s")
    ax_speed.set_xlabel("time s")
    ax_speed.legend(loc="upper right", fontsize=8)
    line = textwrap.fill(world_summary(world), 110)
    fig.suptitle(f"World {trace.world_name}\n{line}", fontsize=9)
    return save_figure(fig, path)


def world_summary(world: Any) -> str:
    """The world's fixed values in one line (slope, payload, floor, battery, latency)."""
    off = [1000.0 * v for v in world["payload_offset_m"]]
    return (
        f"slope pitch {world['slope_pitch_deg']:+.1f}°, roll {world['slope_roll_deg']:+.1f}°; "
        f"payload {1000.0 * world['payload_kg']:.0f} g at ({off[0]:.0f}, {off[1]:.0f}, "
        f"{off[2]:.0f}) mm; floor friction {world['floor_friction']:.2f}; battery sag "
        f"{100.0 * world['battery_sag']:.0f} %; latency {1000.0 * world['latency_s']:.0f} ms; "
        f"{len(world['pushes'])} pushes"
    )
