"""Figs. 14-18: cycle periods over the foot speeds, body speeds over (β, K) (thesis §5)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Dict, Sequence, Tuple

import numpy as np

from dogzilla_gait.evaluation.figures._draw import (
    PathLike,
    contour,
    new_figure,
    rounded,
    save_png,
)
from dogzilla_gait.policies import gait_theory as theory

if TYPE_CHECKING:
    from matplotlib.axes import Axes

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
    fig = new_figure(6.4, 5.0)
    ax = fig.subplots()
    contour(fig, ax, vx, vz, t_d, PERIOD_LEVELS_S, "T_D (s)", PERIOD_LINES_S, "%g s")
    _period_axes(ax)
    ax.set_title(
        "Thesis fig. 14: discontinuous-gait period T_D (eq. 18)\n"
        f"step height h = {h_m * 1000:g} mm, stroke Rx = {stroke_m * 1000:g} mm"
    )
    save_png(fig, path)
    return {
        "h_m": rounded(h_m),
        "stroke_m": rounded(stroke_m),
        "foot_speed_range_mps": list(FOOT_SPEED_RANGE_MPS),
        "T_D_at_0.1_0.1_s": rounded(theory.period_discontinuous(h_m, stroke_m, 0.1, 0.1)),
        "T_D_min_s": rounded(t_d.min()),
        "T_D_max_s": rounded(t_d.max()),
    }


def period_continuous_figure(
    path: PathLike, h_m: float, stroke_m: float, betas: Sequence[float] = BETAS_FIG_15
) -> Dict[str, Any]:
    """Thesis fig. 15: period T_C of the continuous gait over (Vx, Vz), eqs. 19-20."""
    vx, vz = _speed_grid()
    fig = new_figure(12.0, 5.0)
    axes = fig.subplots(1, len(betas))
    summary: Dict[str, Any] = {
        "h_m": rounded(h_m),
        "stroke_m": rounded(stroke_m),
        "betas": list(betas),
    }
    for ax, beta in zip(np.atleast_1d(axes), betas):
        t_c = theory.period_continuous(h_m, stroke_m, vx, vz, beta)
        contour(fig, ax, vx, vz, t_c, PERIOD_LEVELS_S, "T_C (s)", PERIOD_LINES_S, "%g s")
        _period_axes(ax)
        ax.set_title(f"β = {beta:g}")
        key = f"beta_{beta:g}"
        summary[key] = {
            "T_C_at_0.1_0.1_s": rounded(theory.period_continuous(h_m, stroke_m, 0.1, 0.1, beta)),
            "T_C_min_s": rounded(t_c.min()),
            "T_C_max_s": rounded(t_c.max()),
        }
    fig.suptitle(
        "Thesis fig. 15: continuous-gait period T_C = t_t / (1 - β) (eqs. 19-20), "
        f"h = {h_m * 1000:g} mm, Rx = {stroke_m * 1000:g} mm"
    )
    save_png(fig, path)
    # eq. 21 as the thesis states it (T_D = T_C at β = 3/4) against eqs. 18 and 20
    t_d = float(theory.period_discontinuous(h_m, stroke_m, 0.1, 0.1))
    t_c = float(theory.period_continuous(h_m, stroke_m, 0.1, 0.1, 0.75))
    summary["eq21_check_at_0.1_0.1"] = {
        "T_D_s": rounded(t_d),
        "T_C_beta_0.75_s": rounded(t_c),
        "difference_s": rounded(t_d - t_c),
        "note": "T_D - T_C(3/4) = Rx/Vx, the two body-propulsion phases; "
        "T_D = T_C at the discontinuous gait's own duty factor 1 - t_t/T_D",
        "beta_D": rounded(1.0 - float(theory.transfer_time(h_m, stroke_m, 0.1, 0.1)) / t_d),
    }
    return summary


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
    fig = new_figure(6.4, 5.0)
    ax = fig.subplots()
    contour(fig, ax, beta, k, v_c, SPEED_LEVELS_MPS, "v_C (m/s)", (0.05, 0.1, 0.2, 0.4), "%g")
    _beta_k_axes(ax)
    ax.set_title(f"Thesis fig. 16: continuous-gait speed v_C (eq. 22)\nVx = Vz = {v:g} m/s")
    save_png(fig, path)
    at = {
        f"v_C_beta_{b:g}_K_30_mps": rounded(theory.speed_continuous(1 / 30, 1.0, v, v, b))
        for b in (0.5, 0.75, 0.9)
    }
    return dict(
        {"V_mps": v, "v_C_max_mps": rounded(v_c.max()), "v_C_min_mps": rounded(v_c.min())}, **at
    )


def speed_discontinuous_figure(
    path: PathLike, v: float = FOOT_SPEED_FIGS_16_18_MPS
) -> Dict[str, Any]:
    """Thesis fig. 17: discontinuous-gait speed v_D over (β, K), eq. 23 (no β in it)."""
    beta, k = _beta_k_grid()
    _, v_d = _speeds(beta, k, v)
    fig = new_figure(6.4, 5.0)
    ax = fig.subplots()
    levels = tuple(np.round(np.arange(0.0, 0.2001, 0.01), 3))
    contour(fig, ax, beta, k, v_d, levels, "v_D (m/s)", (0.1, 0.15, 0.18, 0.19), "%g")
    _beta_k_axes(ax)
    ax.set_title(
        f"Thesis fig. 17: discontinuous-gait speed v_D (eq. 23)\nVx = Vz = {v:g} m/s; "
        f"independent of β, tends to V/5 = {v / 5:g} m/s"
    )
    save_png(fig, path)
    v30 = float(theory.speed_discontinuous(1 / 30, 1.0, v, v))
    return {
        "V_mps": v,
        "v_D_K_30_mps": rounded(v30),
        "v_D_limit_mps": rounded(v / 5),
        "v_D_K_30_over_limit": rounded(v30 / (v / 5)),
        "v_D_max_mps": rounded(v_d.max()),
        "v_D_spread_over_beta_mps": rounded(np.ptp(v_d, axis=1).max()),
    }


def speed_comparison_figure(
    path: PathLike, v: float = FOOT_SPEED_FIGS_16_18_MPS, betas: Sequence[float] = BETAS_FIG_18
) -> Dict[str, Any]:
    """Thesis fig. 18: v_C (several β) and v_D against K, and where v_C = v_D."""
    k = np.linspace(K_RANGE[0], K_RANGE[1], 300)
    fig = new_figure(11.5, 4.8)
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
    save_png(fig, path)
    return {
        "V_mps": v,
        "beta_equal_speed_K_30": rounded(np.interp(30.0, k, crossing_arr)),
        "beta_equal_speed_K_60": rounded(crossing_arr[-1]),
        "beta_equal_speed_K_1": rounded(crossing_arr[0]),
    }
