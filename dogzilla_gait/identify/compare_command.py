"""``dogzilla-gait compare RUN.jsonl``: a logged replay on the robot against the model.

Reads the log (:func:`~dogzilla_gait.identify.compare.read_run_log`), replays it in the
model of ``--calibration`` (default: the nominal model), prints a short table and, with
``--out``, writes ``compare.json`` and ``compare.png`` (roll, pitch and the front-left
leg's joints, robot against model). Every input is checked before ``--out`` is made, and
both files are written atomically.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any, Dict, List, Optional

from dogzilla_gait.errors import ArtifactError, ParameterError

PLOT_LEG = 0  # FL: the front-left leg's joints are plotted
OUT_FILES = ("compare.json", "compare.png")


def configure_compare(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``compare``."""
    parser.add_argument("log", metavar="RUN.jsonl", help="the log deploy --log wrote")
    parser.add_argument(
        "--distance-m",
        type=float,
        help="how far the robot walked, measured with a tape (m): gives its real speed",
    )
    parser.add_argument(
        "--calibration",
        metavar="F.json",
        help="replay in the model of this robot (dogzilla-gait fit); default the nominal one",
    )
    parser.add_argument("--out", metavar="DIR", help="write compare.json and compare.png here")


def run_compare(args: argparse.Namespace) -> int:
    """Check the inputs, replay the log in the model, print the table, write --out."""
    from dogzilla_gait.identify.compare import compare_run, read_run_log, simulate_run
    from dogzilla_gait.policies.calibration import load_calibration

    if args.distance_m is not None and not (
        math.isfinite(args.distance_m) and args.distance_m >= 0
    ):
        raise ParameterError(
            f"--distance-m {args.distance_m} is not a distance",
            "give the distance the robot walked in metres, e.g. --distance-m 0.42",
        )
    calibration = load_calibration(args.calibration) if args.calibration else None
    run = read_run_log(Path(args.log))
    out = Path(args.out) if args.out else None
    if out is not None:
        taken = [name for name in OUT_FILES if (out / name).exists()]
        if taken:
            raise ArtifactError(f"{out / taken[0]} exists already", "choose another --out folder")
    sim = simulate_run(run, calibration)
    result = compare_run(run, sim, args.distance_m)
    result["calibration"] = args.calibration
    print(speed_line(result["speed"], args.calibration))
    print(f"{run.path}: {result['ticks']} ticks, {run.how_it_ended}; model: "
          f"{args.calibration or 'nominal'}")  # fmt: skip
    print(summary_table(result))
    if out is not None:
        from dogzilla_gait.atomic import undone_on_error, write_json_atomic

        with undone_on_error(out):
            out.mkdir(parents=True, exist_ok=True)
            plot_compare(out / "compare.png", run, sim)
            write_json_atomic(out / "compare.json", result)
        print(f"wrote {out / 'compare.json'} and {out / 'compare.png'}")
    return 0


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
