"""The thesis' design figures, redrawn from this package's functions (``dogzilla-gait analyze``).

One function per figure; each writes a PNG and returns the numbers behind it (JSON-ready),
which :func:`write_all` gathers into the summary. The numbers come from the library
(:mod:`~dogzilla_gait.policies.kinematics`, :mod:`~dogzilla_gait.policies.gait_theory`,
:mod:`~dogzilla_gait.policies.gait`), so a figure shows what the code computes.

matplotlib is imported inside the functions and drawn on an Agg canvas without pyplot (no
global state, no display), so this module imports on the robot, which has no matplotlib.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, List, Sequence, Tuple, Union

import numpy as np

from dogzilla_gait.atomic import atomic_path
from dogzilla_gait.errors import DogzillaError
from dogzilla_gait.policies import gait_theory as theory
from dogzilla_gait.policies.gait import GaitParams, leg_frame_targets, sample_times
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    JOINT_LIMITS_RAD,
    LEG_LIMIT_MM,
    LEGS,
    LegGeometry,
    body_to_leg_frame,
    joint_angles,
    leg_frame_to_body,
    sample_workspace,
    within_joint_limits,
    within_leg_limit,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

PathLike = Union[str, Path]

# Foot-speed range of figs. 14-15 (m/s). The servos turn at ≈10.5 rad/s, ≈1 m/s at the
# foot; the low end keeps the periods within a readable 1-25 s.
FOOT_SPEED_RANGE_MPS = (0.02, 0.5)
# Figs. 16-18 set Vx = Vz = V. With V = 1 m/s the discontinuous gait's top speed V/5 is the
# thesis' "about 0.2 m/s", above which only the continuous gait reaches the speed.
FOOT_SPEED_FIGS_16_18_MPS = 1.0
K_RANGE = (1.0, 60.0)  # h = Rx / K
BETA_RANGE = (0.5, 0.95)
BETAS_FIG_15 = (0.75, 0.5)
BETAS_FIG_18 = (0.5, 0.6, 0.75, 0.9)
# Samples per cycle of fig. 21: any β with two decimals puts every event on a sample.
GAIT_DIAGRAM_SAMPLES = 1200
LEG_LABELS = ("1 front-left", "2 front-right", "3 rear-left", "4 rear-right")  # thesis numbers
LEG_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")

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


# ---------------------------------------------------------------------------------------
# Drawing helpers
# ---------------------------------------------------------------------------------------
def _figure(width_in: float, height_in: float) -> Figure:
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


def _save(fig: Figure, path: PathLike) -> Path:
    """Write the PNG through a temporary file and a rename (no half-written figure)."""
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, format="png")
    return p


def _contour(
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


def _f(value: Any) -> float:
    return float(np.round(float(value), 6)) + 0.0  # + 0.0 turns -0.0 into 0.0


def _gait_label(params: GaitParams) -> str:
    return (
        f"x {params.xs_mm:g}→{params.xg_mm:g} mm, zn {params.zn_mm:g} mm, "
        f"lift {params.zm_mm:g} mm, β = {params.beta:g}, T = {params.period_s:g} s, "
        f"{params.gait}"
    )


# ---------------------------------------------------------------------------------------
# Fig. 10: leg workspace
# ---------------------------------------------------------------------------------------
def workspace_figure(
    path: PathLike,
    n_samples: int = 20000,
    seed: int = 0,
    geometry: LegGeometry = DEFAULT_GEOMETRY,
) -> Dict[str, Any]:
    """Thesis fig. 10: joint angles sampled inside JOINT_LIMITS_RAD, mapped through FK.

    Front-left leg, vendor leg frame (mm, origin at the thigh joint, z down), side, front
    and top views with the vendor LEG_LIMIT box.
    """
    _, feet = sample_workspace(n_samples, "FL", rng=seed, geometry=geometry)
    p = body_to_leg_frame(feet, "FL", geometry)
    inside = within_leg_limit(p)
    corners = np.array(np.meshgrid(*LEG_LIMIT_MM, indexing="ij")).reshape(3, -1).T
    corners_ok = [
        bool(np.all(within_joint_limits(joint_angles(leg_frame_to_body(corners, leg), leg))))
        for leg in LEGS
    ]
    shoulder = np.array([0.0, -geometry.l1_m * 1000, 0.0])  # L1 inboard of the thigh joint

    fig = _figure(13.0, 4.8)
    axes = fig.subplots(1, 3)
    views = [
        (0, 2, "side view (x-z)", "x, forward (mm)", "z, down (mm)"),
        (1, 2, "front view (y-z)", "y, left (mm)", "z, down (mm)"),
        (0, 1, "top view (x-y)", "x, forward (mm)", "y, left (mm)"),
    ]
    for ax, (i, j, name, xlabel, ylabel) in zip(axes, views):
        ax.scatter(
            p[~inside, i],
            p[~inside, j],
            s=1,
            color="tab:blue",
            alpha=0.25,
            lw=0,
            label="feet of sampled joint angles",
        )
        ax.scatter(
            p[inside, i],
            p[inside, j],
            s=1,
            color="tab:green",
            alpha=0.6,
            lw=0,
            label="... inside LEG_LIMIT",
        )
        lo, hi = LEG_LIMIT_MM[i], LEG_LIMIT_MM[j]
        ax.plot(
            [lo[0], lo[1], lo[1], lo[0], lo[0]],
            [hi[0], hi[0], hi[1], hi[1], hi[0]],
            color="tab:red",
            lw=1.5,
            label="vendor LEG_LIMIT",
        )
        ax.plot(0.0, 0.0, "k+", ms=10, label="thigh joint (leg-frame origin)")
        if i == 1 or j == 1:  # the side view looks along the shoulder axis
            ax.plot(shoulder[i], shoulder[j], "kx", ms=8, label="shoulder axis")
        ax.set(title=name, xlabel=xlabel, ylabel=ylabel, aspect="equal")
        ax.grid(alpha=0.3)
        if j == 2:
            ax.invert_yaxis()  # z points down: draw the foot below the hip
    from matplotlib.lines import Line2D

    def dot(color: str, label: str) -> Line2D:  # legend proxy: the scatter dots are tiny
        return Line2D([], [], ls="", marker="o", ms=4, color=color, label=label)

    handles, _ = axes[1].get_legend_handles_labels()
    proxies = [
        dot("tab:blue", "feet of sampled joint angles"),
        dot("tab:green", "inside LEG_LIMIT"),
    ]
    fig.legend(handles=proxies + handles[2:], loc="outside lower center", ncol=5, fontsize=8)
    fig.suptitle(
        "Thesis fig. 10: front-left leg workspace, "
        f"{n_samples} joint-angle samples inside the joint limits through FK (eq. 11)"
    )
    _save(fig, path)
    return {
        "leg": "FL",
        "frame": "vendor leg frame, mm, origin at the thigh joint, z down",
        "samples": int(n_samples),
        "seed": int(seed),
        "joint_limits_deg": np.round(np.rad2deg(JOINT_LIMITS_RAD), 3).tolist(),
        "extent_min_mm": [_f(v) for v in p.min(axis=0)],
        "extent_max_mm": [_f(v) for v in p.max(axis=0)],
        "leg_limit_mm": LEG_LIMIT_MM.tolist(),
        "fraction_inside_leg_limit": _f(inside.mean()),
        "leg_limit_corners_within_joint_limits": dict(zip([leg.name for leg in LEGS], corners_ok)),
    }


# ---------------------------------------------------------------------------------------
# Figs. 14-15: periods over the foot speeds
# ---------------------------------------------------------------------------------------
def _speed_grid(n: int = 97) -> Tuple[np.ndarray, np.ndarray]:
    v = np.linspace(FOOT_SPEED_RANGE_MPS[0], FOOT_SPEED_RANGE_MPS[1], n)
    return np.meshgrid(v, v)  # VX varies along columns, VZ along rows


PERIOD_LEVELS_S = (0.5, 0.75, 1, 1.5, 2, 3, 4, 6, 8, 12, 16, 24, 32)
PERIOD_LINES_S = (1, 2, 4, 8, 16)


def _period_axes(ax: Axes) -> None:
    ax.set(xlabel="Vx, forward foot speed (m/s)", ylabel="Vz, vertical foot speed (m/s)")


def period_discontinuous_figure(path: PathLike, h_m: float, stroke_m: float) -> Dict[str, Any]:
    """Thesis fig. 14: period T_D of the discontinuous gait over (Vx, Vz), eq. 18."""
    vx, vz = _speed_grid()
    t_d = theory.period_discontinuous(h_m, stroke_m, vx, vz)
    fig = _figure(6.4, 5.0)
    ax = fig.subplots()
    _contour(fig, ax, vx, vz, t_d, PERIOD_LEVELS_S, "T_D (s)", PERIOD_LINES_S, "%g s")
    _period_axes(ax)
    ax.set_title(
        "Thesis fig. 14: discontinuous-gait period T_D (eq. 18)\n"
        f"step height h = {h_m * 1000:g} mm, stroke Rx = {stroke_m * 1000:g} mm"
    )
    _save(fig, path)
    return {
        "h_m": _f(h_m),
        "stroke_m": _f(stroke_m),
        "foot_speed_range_mps": list(FOOT_SPEED_RANGE_MPS),
        "T_D_at_0.1_0.1_s": _f(theory.period_discontinuous(h_m, stroke_m, 0.1, 0.1)),
        "T_D_min_s": _f(t_d.min()),
        "T_D_max_s": _f(t_d.max()),
    }


def period_continuous_figure(
    path: PathLike, h_m: float, stroke_m: float, betas: Sequence[float] = BETAS_FIG_15
) -> Dict[str, Any]:
    """Thesis fig. 15: period T_C of the continuous gait over (Vx, Vz), eqs. 19-20."""
    vx, vz = _speed_grid()
    fig = _figure(12.0, 5.0)
    axes = fig.subplots(1, len(betas))
    summary: Dict[str, Any] = {"h_m": _f(h_m), "stroke_m": _f(stroke_m), "betas": list(betas)}
    for ax, beta in zip(np.atleast_1d(axes), betas):
        t_c = theory.period_continuous(h_m, stroke_m, vx, vz, beta)
        _contour(fig, ax, vx, vz, t_c, PERIOD_LEVELS_S, "T_C (s)", PERIOD_LINES_S, "%g s")
        _period_axes(ax)
        ax.set_title(f"β = {beta:g}")
        key = f"beta_{beta:g}"
        summary[key] = {
            "T_C_at_0.1_0.1_s": _f(theory.period_continuous(h_m, stroke_m, 0.1, 0.1, beta)),
            "T_C_min_s": _f(t_c.min()),
            "T_C_max_s": _f(t_c.max()),
        }
    fig.suptitle(
        "Thesis fig. 15: continuous-gait period T_C = t_t / (1 - β) (eqs. 19-20), "
        f"h = {h_m * 1000:g} mm, Rx = {stroke_m * 1000:g} mm"
    )
    _save(fig, path)
    # eq. 21 as the thesis states it (T_D = T_C at β = 3/4) against eqs. 18 and 20
    t_d = float(theory.period_discontinuous(h_m, stroke_m, 0.1, 0.1))
    t_c = float(theory.period_continuous(h_m, stroke_m, 0.1, 0.1, 0.75))
    summary["eq21_check_at_0.1_0.1"] = {
        "T_D_s": _f(t_d),
        "T_C_beta_0.75_s": _f(t_c),
        "difference_s": _f(t_d - t_c),
        "note": "T_D - T_C(3/4) = Rx/Vx, the two body-propulsion phases; "
        "T_D = T_C at the discontinuous gait's own duty factor 1 - t_t/T_D",
        "beta_D": _f(1.0 - float(theory.transfer_time(h_m, stroke_m, 0.1, 0.1)) / t_d),
    }
    return summary


# ---------------------------------------------------------------------------------------
# Figs. 16-18: body speeds over (β, K) with Vx = Vz = V and h = Rx / K
# ---------------------------------------------------------------------------------------
def _beta_k_grid(n: int = 121) -> Tuple[np.ndarray, np.ndarray]:
    beta = np.linspace(BETA_RANGE[0], BETA_RANGE[1], n)
    k = np.linspace(K_RANGE[0], K_RANGE[1], n)
    return np.meshgrid(beta, k)


def _speeds(beta: np.ndarray, k: np.ndarray, v: float) -> Tuple[np.ndarray, np.ndarray]:
    stroke = 1.0  # v_C and v_D depend on Rx only through h = Rx / K
    h = stroke / k
    v_c = theory.speed_continuous(h, stroke, v, v, beta)
    v_d = theory.speed_discontinuous(h, stroke, v, v) * np.ones_like(beta)
    return v_c, v_d


SPEED_LEVELS_MPS = tuple(np.round(np.arange(0.0, 1.0001, 0.025), 3))


def _beta_k_axes(ax: Axes) -> None:
    ax.set(xlabel="duty factor β", ylabel="K = Rx / h (stroke over step height)")


def speed_continuous_figure(path: PathLike, v: float = FOOT_SPEED_FIGS_16_18_MPS) -> Dict[str, Any]:
    """Thesis fig. 16: continuous-gait speed v_C over (β, K), eq. 22."""
    beta, k = _beta_k_grid()
    v_c, _ = _speeds(beta, k, v)
    fig = _figure(6.4, 5.0)
    ax = fig.subplots()
    _contour(fig, ax, beta, k, v_c, SPEED_LEVELS_MPS, "v_C (m/s)", (0.05, 0.1, 0.2, 0.4), "%g")
    _beta_k_axes(ax)
    ax.set_title(f"Thesis fig. 16: continuous-gait speed v_C (eq. 22)\nVx = Vz = {v:g} m/s")
    _save(fig, path)
    at = {
        f"v_C_beta_{b:g}_K_30_mps": _f(theory.speed_continuous(1 / 30, 1.0, v, v, b))
        for b in (0.5, 0.75, 0.9)
    }
    return dict({"V_mps": v, "v_C_max_mps": _f(v_c.max()), "v_C_min_mps": _f(v_c.min())}, **at)


def speed_discontinuous_figure(
    path: PathLike, v: float = FOOT_SPEED_FIGS_16_18_MPS
) -> Dict[str, Any]:
    """Thesis fig. 17: discontinuous-gait speed v_D over (β, K), eq. 23 (no β in it)."""
    beta, k = _beta_k_grid()
    _, v_d = _speeds(beta, k, v)
    fig = _figure(6.4, 5.0)
    ax = fig.subplots()
    levels = tuple(np.round(np.arange(0.0, 0.2001, 0.01), 3))
    _contour(fig, ax, beta, k, v_d, levels, "v_D (m/s)", (0.1, 0.15, 0.18, 0.19), "%g")
    _beta_k_axes(ax)
    ax.set_title(
        f"Thesis fig. 17: discontinuous-gait speed v_D (eq. 23)\nVx = Vz = {v:g} m/s; "
        f"independent of β, tends to V/5 = {v / 5:g} m/s"
    )
    _save(fig, path)
    v30 = float(theory.speed_discontinuous(1 / 30, 1.0, v, v))
    return {
        "V_mps": v,
        "v_D_K_30_mps": _f(v30),
        "v_D_limit_mps": _f(v / 5),
        "v_D_K_30_over_limit": _f(v30 / (v / 5)),
        "v_D_max_mps": _f(v_d.max()),
        "v_D_spread_over_beta_mps": _f(np.ptp(v_d, axis=1).max()),
    }


def speed_comparison_figure(
    path: PathLike, v: float = FOOT_SPEED_FIGS_16_18_MPS, betas: Sequence[float] = BETAS_FIG_18
) -> Dict[str, Any]:
    """Thesis fig. 18: v_C (several β) and v_D against K, and where v_C = v_D."""
    k = np.linspace(K_RANGE[0], K_RANGE[1], 300)
    fig = _figure(11.5, 4.8)
    ax, ax2 = fig.subplots(1, 2)
    for beta in betas:
        ax.plot(k, theory.speed_continuous(1.0 / k, 1.0, v, v, beta), label=f"v_C, β = {beta:g}")
    v_d = theory.speed_discontinuous(1.0 / k, 1.0, v, v)
    ax.plot(k, v_d, "k--", lw=2, label="v_D (any β)")
    ax.axhline(v / 5, color="grey", lw=0.8, ls=":", label=f"V/5 = {v / 5:g} m/s")
    ax.axvline(30, color="grey", lw=0.8, ls="-.", label="K = 30")
    ax.set(xlabel="K = Rx / h", ylabel="body speed (m/s)", title="speeds against K")
    ax.set_ylim(0, None)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    # β at which both gaits are equally fast, for every K
    beta_grid = np.linspace(BETA_RANGE[0], 0.999, 4000)
    crossing = []
    for kk in k:
        diff = theory.speed_continuous(1.0 / kk, 1.0, v, v, beta_grid) - float(
            theory.speed_discontinuous(1.0 / kk, 1.0, v, v)
        )
        crossing.append(np.interp(0.0, -diff, beta_grid))  # diff falls as β rises
    crossing_arr = np.asarray(crossing)
    ax2.plot(k, crossing_arr, color="tab:purple")
    ax2.fill_between(k, BETA_RANGE[0], crossing_arr, color="tab:blue", alpha=0.15)
    ax2.fill_between(k, crossing_arr, 1.0, color="k", alpha=0.1)
    ax2.text(35, 0.62, "continuous faster", fontsize=9)
    ax2.text(5, 0.9, "discontinuous faster", fontsize=9)
    ax2.set(
        xlabel="K = Rx / h",
        ylabel="duty factor β",
        xlim=K_RANGE,
        ylim=(BETA_RANGE[0], 1.0),
        title="β where v_C = v_D",
    )
    ax2.grid(alpha=0.3)
    fig.suptitle(f"Thesis fig. 18: continuous against discontinuous gait, Vx = Vz = {v:g} m/s")
    _save(fig, path)
    return {
        "V_mps": v,
        "beta_equal_speed_K_30": _f(np.interp(30.0, k, crossing_arr)),
        "beta_equal_speed_K_60": _f(crossing_arr[-1]),
        "beta_equal_speed_K_1": _f(crossing_arr[0]),
    }


# ---------------------------------------------------------------------------------------
# Figs. 20-21 and the margins: one cycle of a gait
# ---------------------------------------------------------------------------------------
def foot_trajectory_figure(
    path: PathLike, params: GaitParams, sample_period_s: float
) -> Dict[str, Any]:
    """Thesis fig. 20: x and z of every foot over one cycle (eqs. 29-31), leg frame."""
    t = sample_times(params, sample_period_s)
    feet, contacts = leg_frame_targets(params, t)
    fine_t = np.linspace(0.0, params.period_s, 2001)
    fine, _ = leg_frame_targets(params, fine_t)
    fig = _figure(11.0, 6.4)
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
        f"{_gait_label(params)}; dots: the {sample_period_s * 1000:g} ms samples"
    )
    _save(fig, path)
    summary: Dict[str, Any] = {"samples": len(t), "sample_period_s": sample_period_s, "legs": {}}
    for i, leg in enumerate(LEGS):
        air = np.flatnonzero(~contacts[:, i])
        summary["legs"][leg.name] = {
            "x_range_mm": [_f(feet[:, i, 0].min()), _f(feet[:, i, 0].max())],
            "z_range_mm": [_f(feet[:, i, 2].min()), _f(feet[:, i, 2].max())],
            "transfer_samples": len(air),
            "first_transfer_sample_time_s": _f(t[air[0]]) if len(air) else None,
        }
    summary["stride_m"] = _f(params.stride_m)
    summary["kinematic_speed_mps"] = _f(params.kinematic_speed_mps)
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
    fig = _figure(10.0, 3.6)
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
    _save(fig, path)
    return {
        "beta": params.beta,
        "n_samples": int(n_samples),
        "phases": None if phases is None else [_f(v) for v in phases],
        "step_function_contacts_equal_indicators": bool(np.array_equal(contacts, ind)),
        "duty_factors": [_f(v) for v in ind.mean(axis=0)],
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
    fig = _figure(12.0, 4.6)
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
        f"{_gait_label(params)}"
    )
    _save(fig, path)
    return {
        "com": "body origin",
        "theoretical_lsm_m": _f(params.theoretical_lsm_m),
        "static_margin_min_m": _f(ssm[finite].min()),
        "static_margin_mean_m": _f(ssm[finite].mean()),
        "longitudinal_margin_min_m": _f(lsm[finite].min()),
        "longitudinal_margin_mean_m": _f(lsm[finite].mean()),
        "fraction_statically_stable": _f(np.mean(ssm > 0)),
    }


# ---------------------------------------------------------------------------------------
# All of them
# ---------------------------------------------------------------------------------------
def write_all(
    out_dir: PathLike,
    params: GaitParams,
    sample_period_s: float,
    n_workspace: int = 20000,
    seed: int = 0,
) -> Dict[str, Any]:
    """Write every figure into ``out_dir`` (which must exist) and return their numbers.

    Args:
        out_dir: directory of the PNGs.
        params: the gait of figs. 20-21 and of the margins; its step height and stroke
            also set h and Rx of figs. 14-15.
        sample_period_s: trajectory sample period (the thesis' 0.034 s).
        n_workspace: joint-angle samples of fig. 10.
        seed: random seed of fig. 10.

    Returns:
        ``{"figures": {name: file name}, name: numbers, ...}``.
    """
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
