"""What ``compare`` shows of :func:`~dogzilla_gait.identify.compare.compare_run`'s result:
the speed line, the side-by-side table and the figure of the robot against the model."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Optional

PLOT_LEG = 0  # FL: the front-left leg's joints are plotted


def speed_line(speed: Dict[str, Any], calibration: Optional[str]) -> str:
    """The first line ``compare`` prints: the speed predicted, the speed walked, their ratio.

    The prediction is the model's walk of the logged commands; the walked speed needs the
    tape measure (``--distance-m``), so without it the line says how to give it.
    """
    model = "nominal model" if calibration is None else f"model of {calibration}"
    predicted = f"predicted {speed['model_speed_mps']:.3f} m/s ({model})"
    if speed["robot_speed_mps"] is None:
        return f"speed: {predicted}; walked: not measured (--distance-m M gives it)"
    walked = speed["robot_speed_mps"]
    ratio = speed["robot_over_model"]
    ratio_text = "n/a (the model did not move)" if ratio is None else f"{ratio:.2f}"
    return f"speed: {predicted}, walked {walked:.3f} m/s, walked/predicted {ratio_text}"


def summary_table(result: Dict[str, Any]) -> str:
    """The side-by-side table of :func:`~dogzilla_gait.identify.compare.compare_run`."""
    from dogzilla_gait.tables import Column, format_table

    rows: List[Dict[str, Any]] = []
    for name in ("roll", "pitch"):
        a = result["attitude"][name]
        rows.append(
            dict(what=f"{name} (deg)", robot=a["robot_peak_deg"], model=a["model_peak_deg"])
        )
        rows[-1].update(diff=a["rmse_deg"], how="peak |angle|; RMSE of the difference")
    for name, j in result["joints"].items():
        how = f"RMSE of read-back - model; peak {j['peak_error_deg']:.2f}"
        rows.append(dict(what=f"{name} joints (deg)", diff=j["rmse_deg"], how=how))
    speed = result["speed"]
    real, model = speed["robot_speed_mps"], speed["model_speed_mps"]
    how = f"over {speed['duration_s']:.2f} s"
    if real is None:
        how += "; --distance-m gives the robot's"
    diff = None if real is None else real - model
    rows.append(dict(what="speed (m/s)", robot=real, model=model, diff=diff, how=how))
    columns = (
        Column("", "what", left=True),
        Column("robot", "robot", "{:.3f}"),
        Column("model", "model", "{:.3f}"),
        Column("difference", "diff", "{:.3f}"),
        Column("", "how", left=True),
    )
    return format_table(rows, columns)


def plot_compare(path: Path, run: Any, sim: Any) -> Path:
    """Roll, pitch and the front-left leg's three joints: the robot against the model."""
    from dogzilla_gait.figures_io import new_figure, save_figure
    from dogzilla_gait.identify.compare import robot_traces
    from dogzilla_gait.policies.kinematics import JOINT_NAMES

    real = robot_traces(run)
    t0 = float(run.ticks[0]["t_s"])
    fig = new_figure(8.0, 7.0)
    axes = fig.subplots(5, 1, sharex=True)
    for i, name in enumerate(("roll", "pitch")):
        axes[i].plot(
            real["imu_t"] - t0, real["imu_rpy_deg"][:, i], color="k", lw=1.0, label="robot"
        )
        axes[i].plot(sim.imu_t - t0, sim.imu_rpy_deg[:, i], color="#1f77b4", lw=1.0, label="model")
        axes[i].set_ylabel(f"{name} (deg)")
    axes[0].legend(fontsize=7, loc="best")
    for j, name in enumerate(JOINT_NAMES):
        ax = axes[2 + j]
        if real["servo_deg"].size:
            ax.plot(real["servo_t"] - t0, real["servo_deg"][:, PLOT_LEG, j], ".", ms=2, color="k")
            ax.plot(sim.servo_t - t0, sim.servo_deg[:, PLOT_LEG, j], color="#1f77b4", lw=1.0)
        ax.set_ylabel(f"FL {name} (deg)")
    axes[-1].set_xlabel("time since the first sample (s)")
    fig.suptitle(f"{run.path.name}: robot read-back against the model", fontsize=9)
    return save_figure(fig, path)
