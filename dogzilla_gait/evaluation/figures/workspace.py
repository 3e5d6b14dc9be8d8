"""Fig. 10: the leg workspace, sampled over the joint limits (thesis §4.2)."""

from __future__ import annotations

from typing import Any, Dict, List

import numpy as np

from dogzilla_gait.evaluation.figures._draw import (
    PathLike,
    new_figure,
    rounded,
    save_png,
)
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
    corners_ok = _corners_within_joint_limits()
    shoulder = np.array([0.0, -geometry.l1_m * 1000, 0.0])  # L1 inboard of the thigh joint

    fig = new_figure(13.0, 4.8)
    axes = fig.subplots(1, 3)
    views = [
        (0, 2, "side view (x-z)", "x, forward (mm)", "z, down (mm)"),
        (1, 2, "front view (y-z)", "y, left (mm)", "z, down (mm)"),
        (0, 1, "top view (x-y)", "x, forward (mm)", "y, left (mm)"),
    ]
    for ax, view in zip(axes, views):
        _draw_view(ax, view, p, inside, shoulder)
    _add_legend(fig, axes[1])
    fig.suptitle(
        "Thesis fig. 10: front-left leg workspace, "
        f"{n_samples} joint-angle samples inside the joint limits through FK (eq. 11)"
    )
    save_png(fig, path)
    return {
        "leg": "FL",
        "frame": "vendor leg frame, mm, origin at the thigh joint, z down",
        "samples": int(n_samples),
        "seed": int(seed),
        "joint_limits_deg": np.round(np.rad2deg(JOINT_LIMITS_RAD), 3).tolist(),
        "extent_min_mm": [rounded(v) for v in p.min(axis=0)],
        "extent_max_mm": [rounded(v) for v in p.max(axis=0)],
        "leg_limit_mm": LEG_LIMIT_MM.tolist(),
        "fraction_inside_leg_limit": rounded(inside.mean()),
        "leg_limit_corners_within_joint_limits": dict(zip([leg.name for leg in LEGS], corners_ok)),
    }


def _corners_within_joint_limits() -> List[bool]:
    """Per leg: whether every corner of LEG_LIMIT is reached inside the joint limits."""
    corners = np.array(np.meshgrid(*LEG_LIMIT_MM, indexing="ij")).reshape(3, -1).T
    return [
        bool(np.all(within_joint_limits(joint_angles(leg_frame_to_body(corners, leg), leg))))
        for leg in LEGS
    ]


def _draw_view(ax: Any, view: Any, p: np.ndarray, inside: np.ndarray, shoulder: np.ndarray) -> None:
    """One view: the sampled feet (those inside LEG_LIMIT apart), the box and the joints."""
    i, j, name, xlabel, ylabel = view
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


def _add_legend(fig: Any, ax: Any) -> None:
    """The figure's legend, with large dots standing in for the tiny scatter dots."""
    from matplotlib.lines import Line2D

    def dot(color: str, label: str) -> Line2D:  # legend proxy: the scatter dots are tiny
        return Line2D([], [], ls="", marker="o", ms=4, color=color, label=label)

    handles, _ = ax.get_legend_handles_labels()
    proxies = [
        dot("tab:blue", "feet of sampled joint angles"),
        dot("tab:green", "inside LEG_LIMIT"),
    ]
    fig.legend(handles=proxies + handles[2:], loc="outside lower center", ncol=5, fontsize=8)
