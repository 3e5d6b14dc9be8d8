"""The report's figures: feet against the step function, gait diagram, speed and margin, parameters.

Each function takes :class:`~dogzilla_gait.evaluation.trace.EpisodeTrace` objects, writes one PNG
and returns its path. Figures are drawn with matplotlib's Agg canvas directly (no pyplot
state, no display).
"""

from __future__ import annotations

from pathlib import Path
from typing import List, Sequence, Tuple, Union

import numpy as np

from dogzilla_gait.evaluation.trace import EpisodeTrace
from dogzilla_gait.figures_io import new_figure as _figure
from dogzilla_gait.figures_io import save_figure as _save
from dogzilla_gait.policies.gait import PARAM_RANGES
from dogzilla_gait.policies.kinematics import LEG_NAMES

PathLike = Union[str, Path]
MEASURED = "#1f77b4"
PLANNED = "#d62728"
SUPPORT_SHADE = "#bbbbbb"
CONDITION_COLORS = {"nominal": "#1f77b4", "randomised": "#ff7f0e"}
# Cycles left out at the start of the foot-trajectory plot (the step from standing) and
# how many follow: enough to see the steady gait, few enough to read the curves.
FOOT_PLOT_SKIP_CYCLES = 1
FOOT_PLOT_CYCLES = 3


def runs(flags: np.ndarray) -> List[Tuple[int, int]]:
    """``(start, stop)`` index pairs of the True stretches of a 1-D bool array."""
    f = np.concatenate([[0], np.asarray(flags, dtype=np.int8), [0]])
    edges = np.flatnonzero(np.diff(f))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def foot_window(trace: EpisodeTrace) -> slice:
    """The steps the foot-trajectory plot shows: after the first cycle, three cycles."""
    n_cycles = len(trace.cycles)
    skip = FOOT_PLOT_SKIP_CYCLES if n_cycles > FOOT_PLOT_SKIP_CYCLES else 0
    first, last = skip + 1, min(n_cycles, skip + FOOT_PLOT_CYCLES)
    idx = np.flatnonzero((trace.cycle >= first) & (trace.cycle <= last))
    if idx.size == 0:
        return slice(0, len(trace.t_s))
    return slice(int(idx[0]), int(idx[-1]) + 1)


def plot_foot_trajectories(trace: EpisodeTrace, path: PathLike) -> Path:
    """Measured feet against the planned step function, leg frame, all four legs.

    Rows are legs (FL, FR, RL, RR); columns x(t), z(t) and the x-z path. Planned is the
    target the env sent (thesis eqs. 29-31 at the held sample times), measured the foot
    site relative to the body from the sensors and the base pose. Grey spans mark the
    planned support phases. The z axes point up (the leg frame's z points down).
    """
    window = foot_window(trace)
    t = trace.t_s[window]
    cycles = np.unique(trace.cycle[window])
    fig = _figure(11.0, 9.0)
    axes = fig.subplots(4, 3, gridspec_kw={"width_ratios": [2.2, 2.2, 1.2]})
    for leg, name in enumerate(LEG_NAMES):
        ax_x, ax_z, ax_p = axes[leg]
        planned = trace.planned_mm[window, leg]
        measured = trace.feet_mm[window, leg]
        for start, stop in runs(trace.planned_support[window, leg]):
            for ax in (ax_x, ax_z):
                end = t[min(stop, len(t) - 1)]
                ax.axvspan(t[start], end, color=SUPPORT_SHADE, alpha=0.35, lw=0)
        ax_x.plot(t, planned[:, 0], color=PLANNED, lw=1.2, ls="--", label="planned")
        ax_x.plot(t, measured[:, 0], color=MEASURED, lw=1.4, label="measured")
        ax_z.plot(t, planned[:, 2], color=PLANNED, lw=1.2, ls="--")
        ax_z.plot(t, measured[:, 2], color=MEASURED, lw=1.4)
        ax_z.invert_yaxis()
        ax_p.plot(planned[:, 0], planned[:, 2], color=PLANNED, lw=1.2, ls="--")
        ax_p.plot(measured[:, 0], measured[:, 2], color=MEASURED, lw=1.2)
        ax_p.invert_yaxis()
        ax_x.set_ylabel(f"{name}\nx (mm)")
        ax_z.set_ylabel("z (mm, down)")
        ax_p.set_ylabel("z (mm)")
        for ax in axes[leg]:
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=2)
    axes[0, 0].set_title("foot x over time")
    axes[0, 1].set_title("foot z over time (lift is up)")
    axes[0, 2].set_title("foot path x-z")
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("time (s)")
    axes[-1, 2].set_xlabel("x (mm)")
    span = f"cycle {cycles[0]}" if len(cycles) == 1 else f"cycles {cycles[0]}-{cycles[-1]}"
    fig.suptitle(
        f"Feet in the leg frame, planned vs measured ({trace.label}, {span}; "
        f"latency {trace.latency_s * 1000:.0f} ms, grey: planned support)"
    )
    return _save(fig, path)


def contact_agreement(trace: EpisodeTrace) -> np.ndarray:
    """Fraction of steps where measured contact equals planned support, per leg ``(4,)``."""
    if len(trace.t_s) == 0:
        return np.zeros(len(LEG_NAMES))
    return np.mean(trace.contacts == trace.planned_support, axis=0)


def plot_gait_diagram(trace: EpisodeTrace, path: PathLike) -> Path:
    """Gait diagram: measured foot contact (dark) inside the planned support (light).

    One lane per leg; time on x. The percentage per leg is how much of the time the
    measured contact agrees with the plan.
    """
    t0 = trace.dt_s
    agreement = contact_agreement(trace)
    fig = _figure(11.0, 3.2)
    ax = fig.subplots()
    for lane in range(len(LEG_NAMES)):
        y = len(LEG_NAMES) - 1 - lane
        planned = [
            (t0 + a * trace.dt_s, (b - a) * trace.dt_s)
            for a, b in runs(trace.planned_support[:, lane])
        ]
        measured = [
            (t0 + a * trace.dt_s, (b - a) * trace.dt_s) for a, b in runs(trace.contacts[:, lane])
        ]
        ax.broken_barh(planned, (y - 0.4, 0.8), facecolors="#f4b6b6", edgecolors="none")
        ax.broken_barh(measured, (y - 0.2, 0.4), facecolors="#1f4e79", edgecolors="none")
    for cycle in trace.cycles[1:]:
        ax.axvline(cycle.start_s, color="k", lw=0.6, alpha=0.4)
    ax.set_yticks(range(len(LEG_NAMES)))
    ax.set_yticklabels(
        [f"{n}  {agreement[i] * 100:.0f} %" for i, n in reversed(list(enumerate(LEG_NAMES)))]
    )
    ax.set_xlim(0.0, max(trace.duration_s, trace.dt_s))
    ax.set_ylim(-0.6, len(LEG_NAMES) - 0.4)
    ax.set_xlabel("time (s); vertical lines: cycle starts")
    from matplotlib.patches import Patch

    ax.legend(
        handles=[
            Patch(color="#f4b6b6", label="planned support"),
            Patch(color="#1f4e79", label="measured contact"),
        ],
        loc="upper right",
        fontsize=8,
        ncol=2,
        framealpha=0.9,
    )
    ax.set_title(f"Gait diagram ({trace.label}); % = time measured contact agrees with plan")
    return _save(fig, path)


def _cycle_series(trace: EpisodeTrace, attr: str) -> Tuple[np.ndarray, np.ndarray]:
    """(cycle end times, values) of a per-cycle quantity, skipping missing values."""
    ends, values = [], []
    for i, c in enumerate(trace.cycles):
        value = getattr(c, attr)
        if value is None:
            continue
        stop = trace.cycles[i + 1].start_s if i + 1 < len(trace.cycles) else trace.duration_s
        ends.append((c.start_s, stop))
        values.append(value)
    return np.asarray(ends).reshape(-1, 2), np.asarray(values, dtype=float)


def plot_speed_margin(traces: Sequence[EpisodeTrace], path: PathLike) -> Path:
    """Forward speed and stability margin over time, with V_ref and S_ref.

    Thin lines: averages over a trailing window one cycle long (they equal the cycle's
    value at each cycle's end); bold bars: each cycle's value as the cost sees it.
    """
    fig = _figure(11.0, 5.6)
    ax_v, ax_s = fig.subplots(2, 1, sharex=True)
    for trace in traces:
        color = CONDITION_COLORS.get(trace.condition, "#2ca02c")
        ax_v.plot(trace.t_s, trace.speed_over_last_cycle(), color=color, lw=0.8, alpha=0.6)
        ax_s.plot(trace.t_s, trace.margin_m * 1000, color=color, lw=0.5, alpha=0.25)
        ax_s.plot(trace.t_s, trace.margin_over_last_cycle() * 1000, color=color, lw=0.8, alpha=0.7)
        spans, speeds = _cycle_series(trace, "speed_mps")
        for (a, b), v in zip(spans, speeds):
            ax_v.plot([a, b], [v, v], color=color, lw=3.0, solid_capstyle="butt")
        spans, margins = _cycle_series(trace, "margin_mean_m")
        for (a, b), s in zip(spans, margins):
            ax_s.plot([a, b], [s * 1000, s * 1000], color=color, lw=3.0, solid_capstyle="butt")
        ax_v.plot([], [], color=color, lw=3.0, label=f"{trace.condition}: per cycle")
        kinematic = [c.params.kinematic_speed_mps for c in trace.cycles]
        starts = [c.start_s for c in trace.cycles] + [trace.duration_s]
        ax_v.step(starts, kinematic + kinematic[-1:], where="post", color=color, lw=0.8, ls=":")
    ref = traces[0]
    if len(ref.cycles) > 1:  # evaluate_params leaves the first cycle out of its statistics
        for ax in (ax_v, ax_s):
            ax.axvspan(0.0, ref.cycles[1].start_s, color="#999999", alpha=0.12, lw=0)
        ax_v.plot([], [], color="#999999", alpha=0.3, lw=6, label="warm-up (not in the metrics)")
    ax_v.axhline(ref.target_speed_mps, color="k", ls="--", lw=1.2, label="target V_ref")
    ax_v.plot([], [], color="grey", ls=":", lw=0.8, label="kinematic (stride / period)")
    ax_s.axhline(ref.stability_ref_m * 1000, color="k", ls="--", lw=1.2, label="S_ref")
    ax_s.axhline(0.0, color="#d62728", lw=0.8, label="0: COM leaves the support polygon")
    ax_v.set_ylabel("forward speed (m/s)")
    ax_s.set_ylabel("stability margin (mm)")
    ax_s.set_xlabel("time (s)")
    ax_v.legend(loc="lower right", fontsize=8, ncol=2)
    ax_s.legend(loc="lower right", fontsize=8, ncol=2)
    for ax in (ax_v, ax_s):
        ax.grid(True, alpha=0.3)
    ax_v.set_title(
        f"Speed and stability margin at target {ref.target_speed_mps:.3f} m/s "
        "(thin: over the last cycle; bold: per cycle)"
    )
    return _save(fig, path)


def plot_parameters(traces: Sequence[EpisodeTrace], path: PathLike) -> Path:
    """The gait parameters of every cycle (what the policy or the gait file chose)."""
    from matplotlib.ticker import MaxNLocator

    names = list(PARAM_RANGES)
    chosen = set(traces[0].chosen_fields)
    fig = _figure(11.0, 4.6)
    axes = fig.subplots(2, 4, sharex=True).reshape(-1)
    for ax, name in zip(axes, names):
        unit = PARAM_RANGES[name][2]
        for trace in traces:
            color = CONDITION_COLORS.get(trace.condition, "#2ca02c")
            idx = [c.index for c in trace.cycles]
            values = [getattr(c.params, name) for c in trace.cycles]
            ax.plot(idx, values, marker="o", ms=3, color=color, lw=1.2, label=trace.condition)
        tag = " - chosen by the policy" if name in chosen else ""
        ax.set_title(f"{name}" + (f" ({unit})" if unit else "") + tag, fontsize=9)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
        ax.margins(y=0.25)
    for ax in axes[4:]:
        ax.set_xlabel("cycle")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Gait parameters per cycle (target {traces[0].target_speed_mps:.3f} m/s)")
    return _save(fig, path)
