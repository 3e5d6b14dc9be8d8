"""Figs. 20-21 and the margins: one cycle of a gait (trajectory, gait diagram, stability)."""

from __future__ import annotations

from typing import Any, Dict, List

import numpy as np

from dogzilla_gait.evaluation.figures._draw import (
    PathLike,
    gait_label,
    new_figure,
    rounded,
    save_png,
)
from dogzilla_gait.policies import gait_theory as theory
from dogzilla_gait.policies.gait import GaitParams, leg_frame_targets, sample_times
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    LEGS,
    LegGeometry,
    leg_frame_to_body,
)

# Samples per cycle of fig. 21: any β with two decimals puts every event on a sample.
GAIT_DIAGRAM_SAMPLES = 1200
LEG_LABELS = ("1 front-left", "2 front-right", "3 rear-left", "4 rear-right")  # thesis numbers
LEG_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def foot_trajectory_figure(
    path: PathLike, params: GaitParams, sample_period_s: float
) -> Dict[str, Any]:
    """Thesis fig. 20: x and z of every foot over one cycle (eqs. 29-31), leg frame."""
    t = sample_times(params, sample_period_s)
    feet, contacts = leg_frame_targets(params, t)
    fine_t = np.linspace(0.0, params.period_s, 2001)
    fine, _ = leg_frame_targets(params, fine_t)
    fig = new_figure(11.0, 6.4)
    ax_x, ax_z = fig.subplots(2, 1, sharex=True)
    for i, (label, color) in enumerate(zip(LEG_LABELS, LEG_COLORS)):
        ax_x.plot(fine_t, fine[:, i, 0], color=color, lw=1, alpha=0.6)
        ax_x.plot(t, feet[:, i, 0], ".", color=color, ms=3, label=label)
        ax_z.plot(fine_t, fine[:, i, 2], color=color, lw=1, alpha=0.6)
        ax_z.plot(t, feet[:, i, 2], ".", color=color, ms=3, label=label)
    ax_x.set(ylabel="x, forward (mm)")
    ax_z.set(ylabel="z, down (mm)", xlabel="time (s)")
    ax_z.invert_yaxis()  # a lift goes up on the page
    for ax in (ax_x, ax_z):
        ax.grid(alpha=0.3)
    ax_x.legend(ncol=4, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, 1.22))
    fig.suptitle(
        "Thesis fig. 20: foot trajectories over one cycle (step function, eqs. 29-31), "
        "vendor leg frame\n"
        f"{gait_label(params)}; dots: the {sample_period_s * 1000:g} ms samples"
    )
    save_png(fig, path)
    summary: Dict[str, Any] = {"samples": len(t), "sample_period_s": sample_period_s, "legs": {}}
    for i, leg in enumerate(LEGS):
        air = np.flatnonzero(~contacts[:, i])
        summary["legs"][leg.name] = {
            "x_range_mm": [rounded(feet[:, i, 0].min()), rounded(feet[:, i, 0].max())],
            "z_range_mm": [rounded(feet[:, i, 2].min()), rounded(feet[:, i, 2].max())],
            "transfer_samples": len(air),
            "first_transfer_sample_time_s": rounded(t[air[0]]) if len(air) else None,
        }
    summary["stride_m"] = rounded(params.stride_m)
    summary["kinematic_speed_mps"] = rounded(params.kinematic_speed_mps)
    return summary


def _event_sequence(indicators: np.ndarray) -> List[int]:
    """Thesis leg numbers in the order the legs lift off within the cycle."""
    n = len(indicators)
    lifts = []
    for leg in range(indicators.shape[1]):
        col = indicators[:, leg]
        off = [k for k in range(n) if col[k - 1] and not col[k]]
        if off:
            lifts.append((off[0], leg + 1))
    return [leg for _, leg in sorted(lifts)]


def gait_diagram_figure(
    path: PathLike, params: GaitParams, n_samples: int = GAIT_DIAGRAM_SAMPLES
) -> Dict[str, Any]:
    """Thesis fig. 21: gait diagram of the support indicators of listing 13.

    Drawn on ``n_samples`` per cycle rather than the trajectory's samples: listing 13
    rounds every phase to a whole sample, which on the thesis' 118 samples of 34 ms moves
    some events by a sample. The summary records whether the step function's contacts,
    sampled on the same grid, equal the indicators.
    """
    if params.gait == "continuous":
        phases = theory.leg_phases(params.beta)
        ind = theory.support_indicators(params.beta, n_samples)
    else:  # the wave gait's own timing (4-2-3-1 with two body-propulsion phases)
        phases = None
        ind = leg_frame_targets(params, np.arange(n_samples) * params.period_s / n_samples)[1]
    dt = params.period_s / n_samples
    contacts = leg_frame_targets(params, np.arange(n_samples) * dt)[1]
    fig = new_figure(10.0, 3.6)
    ax = fig.subplots()
    for i, color in enumerate(LEG_COLORS):
        row = len(LEGS) - 1 - i  # leg 1 on top
        # runs of ground contact; one that wraps round the cycle is drawn as two bars
        edges = np.diff(np.concatenate([[0], ind[:, i].astype(int), [0]]))
        runs = zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))
        bars = [(start * dt, (end - start) * dt) for start, end in runs]
        ax.broken_barh(bars, (row - 0.35, 0.7), color=color)
    ax.set_yticks(range(len(LEGS)))
    ax.set_yticklabels(list(reversed(LEG_LABELS)))
    ax.set(xlim=(0, params.period_s), xlabel="time (s)")
    ax.grid(axis="x", alpha=0.3)
    sequence = _event_sequence(ind)
    source = (
        "support indicators, listing 13"
        if phases is not None
        else "contacts of the two-phase wave gait, eq. 17"
    )
    ax.set_title(
        f"Thesis fig. 21: gait diagram ({source})\n{params.gait} gait, β = {params.beta:g}, "
        f"T = {params.period_s:g} s; bars: foot on the ground; lift-off order "
        + "-".join(str(s) for s in sequence)
    )
    save_png(fig, path)
    return {
        "beta": params.beta,
        "n_samples": int(n_samples),
        "phases": None if phases is None else [rounded(v) for v in phases],
        "step_function_contacts_equal_indicators": bool(np.array_equal(contacts, ind)),
        "duty_factors": [rounded(v) for v in ind.mean(axis=0)],
        "event_sequence": sequence,
        "max_feet_in_air": int((~ind).sum(axis=1).max()),
    }


def stability_figure(
    path: PathLike,
    params: GaitParams,
    sample_period_s: float,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
) -> Dict[str, Any]:
    """Longitudinal margins of eqs. 14-16 over β, and the margins of one gait cycle.

    The measured margins take the centre of mass at the body origin (the base frame B).
    """
    beta = np.linspace(0.5, 0.999, 300)
    t = np.linspace(0.0, params.period_s, 1201)[:-1]
    feet_mm, contacts = leg_frame_targets(params, t)
    feet = leg_frame_to_body(feet_mm, None, geometry)
    com = np.zeros(2)
    ssm = theory.static_stability_margin(com, feet[..., :2], contacts)
    lsm = theory.longitudinal_stability_margin(com, feet[..., :2], contacts)
    fig = new_figure(12.0, 4.6)
    ax, ax2 = fig.subplots(1, 2)
    ax.plot(beta, theory.lsm_continuous_normalised(beta), label="continuous, eq. 15")
    disc = beta >= 0.75
    ax.plot(
        beta[disc],
        theory.lsm_discontinuous(1.0) * np.ones(disc.sum()),
        "k--",
        label="discontinuous, eq. 16",
    )
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set(
        xlabel="duty factor β",
        ylabel="S_LSM / Rx (stroke units)",
        title="longitudinal margin of the wave gaits",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    finite = np.isfinite(ssm)
    ax2.plot(t[finite], 1000 * ssm[finite], label="static margin S_SM")
    ax2.plot(t[finite], 1000 * lsm[finite], label="longitudinal margin S_LSM")
    theory_mm = 1000 * params.theoretical_lsm_m
    ax2.axhline(theory_mm, color="k", ls="--", lw=1, label=f"eq. 14/16: {theory_mm:.3g} mm")
    ax2.axhline(0.0, color="grey", lw=0.8)
    ax2.set(xlabel="time (s)", ylabel="margin (mm)", title="this gait, COM at the body origin")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle(
        "Stability margins (thesis §2.2, eqs. 14-16; the reference margins of fig. 13)\n"
        f"{gait_label(params)}"
    )
    save_png(fig, path)
    return {
        "com": "body origin",
        "theoretical_lsm_m": rounded(params.theoretical_lsm_m),
        "static_margin_min_m": rounded(ssm[finite].min()),
        "static_margin_mean_m": rounded(ssm[finite].mean()),
        "longitudinal_margin_min_m": rounded(lsm[finite].min()),
        "longitudinal_margin_mean_m": rounded(lsm[finite].mean()),
        "fraction_statically_stable": rounded(np.mean(ssm > 0)),
    }
