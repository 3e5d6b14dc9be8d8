"""``dogzilla-gait evaluate``: a gait file or a trained run's policy, scored and reported."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any, Optional, Tuple

from dogzilla_gait.arguments import add
from dogzilla_gait.commands.shared import add_calibration_argument
from dogzilla_gait.errors import ArtifactError, ConfigError


def configure_evaluate(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait evaluate``."""
    parser.add_argument(
        "run_dir",
        nargs="?",
        help="a training run directory: its policy chooses the parameters every cycle",
    )
    parser.add_argument(
        "--gait", help="a gait file (JSON) to evaluate, e.g. configs/gaits/thesis.json"
    )
    add(parser, "--episodes", "episodes per target speed")
    add(parser, "--seed", "first episode seed")
    add(
        parser,
        "--target-speed",
        "target speed (m/s); repeat for several (default: the gait's or run's, else 0.10)",
    )
    add(parser, "--cycles", "gait cycles per episode", default=10)
    add(parser, "--physics-timestep", "physics timestep, s (default: the model's 0.002)")
    add(
        parser,
        "--randomize",
        "also evaluate in randomised worlds (foot friction, masses, servo gains, "
        "40-100 ms latency; one world per episode) and report what the gait keeps",
    )
    parser.add_argument(
        "--pareto",
        metavar="PARETO.json",
        help="add the front of a `pareto` run (its pareto.json) to the report",
    )
    add(parser, "--json", "write the metrics to this JSON file")
    parser.add_argument("--video", help="write a video of the first episodes to this .mp4")
    parser.add_argument(
        "--report",
        metavar="DIR",
        help="write a report folder (report.html, MP4, GIF, plots, JSON; with --command or"
        " --path: the walked path over the commanded one and its numbers); default for a run:"
        " RUN_DIR/report",
    )
    parser.add_argument(
        "--no-report", action="store_true", help="no report folder (for a run directory)"
    )
    parser.add_argument(
        "--video-size",
        default="480x360",
        metavar="WxH",
        help="video frame size in pixels (default 480x360)",
    )
    parser.add_argument(
        "--fps", type=float, default=30.0, help="video frames per simulated second (default 30)"
    )
    parser.add_argument(
        "--render-quality",
        choices=("full", "fast"),
        default="full",
        help="full: shadows and floor reflections; fast: neither, about 4x faster to render"
        " without a GPU (default full)",
    )
    add(parser, "--force", "replace existing --json/--video/--report outputs")
    add_calibration_argument(parser, "evaluate on")
    parser.add_argument(
        "--world",
        help="a residual run (DogzillaResidual-v0) is traced in this held-out world "
        "(default uphill-pushes)",
    )
    steer = parser.add_argument_group("steering tables (--gait TABLE.json)")
    steer.add_argument("--command", metavar="VX,VY,WZ", help="walk this command (m/s, m/s, rad/s)")
    steer.add_argument(
        "--path", metavar="PATH.json", help="walk these segments (deploy --path's file)"
    )
    steer.add_argument(
        "--duration", type=float, default=6.0, help="how long --command is walked, s (default 6)"
    )
    steer.add_argument(
        "--figure", metavar="PATH.png", help="draw the walked path over the commanded one here"
    )


def _video_size(text: str) -> Tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(
            f"--video-size {text!r} is not WIDTHxHEIGHT", "use e.g. --video-size 480x360"
        ) from None
    return width, height


def run_evaluate(args: argparse.Namespace) -> int:
    """Evaluate a gait file or a run's policy; print a table, write JSON, video, report."""
    import shutil

    from dogzilla_gait.evaluation import outputs, subjects
    from dogzilla_gait.evaluation import report as rep

    if args.command or args.path:
        return _evaluate_steering(args.gait, args)
    _check_one_subject(args)
    width, height = _video_size(args.video_size)
    report_dir = _report_dir(args)
    outputs.check_outputs(args.json, args.video, report_dir, args.force)
    pareto = outputs.read_pareto(args.pareto, report_dir) if args.pareto else None
    if args.run_dir:
        run = subjects.load_trained_run(Path(args.run_dir))
        if run.config.env_id != "DogzillaGait-v1":  # a per-tick policy: a trace in a world
            from dogzilla_gait.evaluation.residual_report import evaluate_residual_run

            speeds = args.target_speed or subjects.run_speeds(run)
            return evaluate_residual_run(
                run, speeds, args.world, args.cycles, report_dir, args.force, args.json
            )
        subject, speeds = subjects.policy_subject(run, Path(args.run_dir), args.target_speed)
    else:
        subject, speeds = subjects.gait_subject(
            args.gait, args.target_speed, bool(args.calibration)
        )
    if args.calibration:
        subject = subjects.with_calibration(subject, args.calibration)
    if args.physics_timestep is not None:
        subject = subjects.with_timestep(subject, args.physics_timestep)
    render = bool(args.video or report_dir)
    settings = rep.Settings(
        speeds=tuple(speeds),
        episodes=args.episodes,
        seed=args.seed,
        cycles=args.cycles,
        randomize=args.randomize,
        render=render,
        width=width,
        height=height,
        fps=args.fps,
        quality=args.render_quality,
    )
    work_dir = outputs.make_work_dir(report_dir, args.video) if render else None
    try:
        evaluation = rep.evaluate(subject, settings, work_dir=work_dir)
        _print_evaluation(subject.name, args, evaluation)
        written = outputs.write_outputs(
            evaluation,
            work_dir,
            title=f"Evaluation of {subject.name}",
            json_path=args.json,
            video_path=args.video,
            report_dir=report_dir,
            force=args.force,
            pareto=pareto,
        )
    finally:
        if work_dir is not None and work_dir.exists():
            shutil.rmtree(work_dir, ignore_errors=True)
    for path in written:
        print(f"wrote {path}")
    return 0


def _check_one_subject(args: argparse.Namespace) -> None:
    """Refuse both a run directory and --gait, or neither."""
    if args.run_dir and args.gait:
        raise ConfigError(
            "give either a run directory or --gait, not both",
            f"to evaluate the run's exported gait: --gait {args.run_dir}/best_gait.json",
        )
    if not args.run_dir and not args.gait:
        raise ConfigError("nothing to evaluate", "pass --gait FILE.json or a run directory")


def _report_dir(args: argparse.Namespace) -> Optional[Path]:
    """Where the HTML report goes: --report, else a run's report/ folder; None with --no-report."""
    report_dir: Optional[Path] = Path(args.report) if args.report else None
    if args.run_dir and report_dir is None and not args.no_report:
        report_dir = Path(args.run_dir) / "report"
    if args.no_report:
        report_dir = None
    return report_dir


def _print_evaluation(name: str, args: argparse.Namespace, evaluation: Any) -> None:
    """Print the evaluation: its metrics table, every flag and the robustness lines."""
    from dogzilla_gait.envs import metrics
    from dogzilla_gait.evaluation.tables import format_metrics, robustness_lines

    worlds = " (nominal and randomised worlds)" if args.randomize else ""
    print(f"{name}: {args.episodes} episode(s) x {args.cycles} cycles per speed{worlds}")
    print(format_metrics(evaluation.rows))
    for row in evaluation.rows:
        for flag in row["flags"]:
            print(f"flag at {row[metrics.TARGET_SPEED]:.3f} m/s ({row['condition']}): {flag}")
    for line in robustness_lines(evaluation.report):
        print(line)


def _evaluate_steering(gait: Optional[str], args: argparse.Namespace) -> int:
    """``--command`` / ``--path`` on a steering table: print the end's errors, write
    ``--json``, ``--figure`` and ``--report``."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.evaluation.outputs import check_outputs
    from dogzilla_gait.evaluation.steering import run_steering_evaluation

    if not gait or args.run_dir:
        raise ConfigError(
            "--command and --path walk a steering table", "give --gait TABLE.json (no run dir)"
        )
    if args.command and args.path:
        raise ConfigError("--command and --path both given", "give one of them")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration {args.duration} is not a duration", "give seconds > 0")
    check_outputs(args.json, None, args.report, args.force)
    if args.figure and not args.figure.endswith(".png"):
        raise ConfigError(f"--figure {args.figure} is not a .png", "name it e.g. path.png")
    if args.figure and Path(args.figure).exists() and not args.force:
        raise ArtifactError(f"{args.figure} exists already", "choose another name, or --force")
    result, written = run_steering_evaluation(
        gait, args.command, args.path, args.duration, args.figure, args.calibration, args.report
    )
    print(
        f"walked {len(result['walked']) - 1} cycles: the end is "
        f"{result['end_position_error_m']:.3f} m and {result['end_heading_error_deg']:+.1f} deg "
        f"from the commanded end; path error mean {result['path_error_mean_m']:.3f} m, max "
        f"{result['path_error_max_m']:.3f} m; falls {result['falls']}"
    )
    if args.json:
        write_json_atomic(args.json, result, overwrite=args.force)
        print(f"wrote {args.json}")
    for path in written:
        print(f"wrote {path}")
    return 0
