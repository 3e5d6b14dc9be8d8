"""``dogzilla-gait pareto``: the front of speed, cost of transport and minimum margin.

The study and the reference gaits' evaluation are :mod:`dogzilla_gait.train.pareto`, the
figure :mod:`dogzilla_gait.evaluation.pareto`. Heavy imports (Optuna, MuJoCo, matplotlib)
happen inside :func:`run_pareto`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dogzilla_gait.arguments import BASELINE_GAIT, add
from dogzilla_gait.commands.shared import EXIT_INTERRUPTED, add_set_argument, command_line


def configure_pareto(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait pareto``."""
    parser.add_argument("--config", help="pareto config (YAML), e.g. configs/pareto.yaml")
    add_set_argument(parser, "pareto.sampler=tpe")
    parser.add_argument("--out", help="output directory to create (default runs/<config>-<time>)")
    parser.add_argument("--storage", help="Optuna RDB URL (default: sqlite:///OUT/pareto.db)")
    parser.add_argument("--study", help="study name (default: the config's pareto.study)")
    parser.add_argument("--trials", type=int, help="completed trials (default: the config's)")
    add(parser, "--baseline", f"the baseline gait placed on the front (default {BASELINE_GAIT})")
    parser.add_argument(
        "--reference",
        nargs="+",
        default=[],
        metavar="FILE.json",
        help="more gait files placed on the front, every row of a table "
        "(e.g. configs/gaits/fast.json, a run's best_gait.json)",
    )
    add(parser, "--no-progress")


def run_pareto(args: argparse.Namespace) -> int:
    """Run the study; write pareto.json, pareto.png, pareto.txt and trials.csv."""
    from dogzilla_gait.atomic import undone_on_error, write_json_atomic, write_text_atomic
    from dogzilla_gait.errors import ConfigError
    from dogzilla_gait.evaluation.pareto import plot_pareto
    from dogzilla_gait.policies.gait_file import load_gait_file
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train import pareto as pareto_study
    from dogzilla_gait.train import study_config
    from dogzilla_gait.train.artifacts import default_run_dir
    from dogzilla_gait.train.run_dir import RunDir
    from dogzilla_gait.train.storage import safe_url

    if not args.config:
        raise ConfigError("no config given", "pass --config configs/pareto.yaml")
    if args.trials is not None and args.trials < 1:
        raise ConfigError("--trials must be at least 1", "e.g. --trials 40")
    config = train_config.load(study_config.ParetoConfig, args.config, args.overrides)
    # Refuse an unreadable reference before anything is made.
    gaits = [(path, load_gait_file(path)) for path in [args.baseline, *args.reference]]
    out = Path(args.out) if args.out else default_run_dir(Path(args.config).stem)
    storage = args.storage or f"sqlite:///{(out / pareto_study.DB_FILE).resolve()}"
    study_name = args.study or config.pareto.study
    n_trials = args.trials or config.pareto.n_trials
    # Nothing half-made: the folder goes again if anything fails before its files are written.
    with undone_on_error(out):
        run = RunDir.create(
            out, config, command_line(), storage=safe_url(storage), study_prefix=study_name
        )
        opened = pareto_study.open_pareto(config, storage, study_name)
        sample_period_s = opened.env.control_period_s
        print(f"pareto directory {out}; storage {safe_url(storage)}; study {study_name}")
        with run.stopping("stopping after this trial") as stop:
            result = pareto_study.run_pareto(
                config, opened, n_trials, stop, progress=not args.no_progress
            )
        references = pareto_study.evaluate_references(config, gaits, result.front)
        doc = pareto_study.pareto_document(
            config, result, references, study_name, storage, sample_period_s
        )
        table = pareto_study.format_front(doc)
        pareto_study.write_trials_csv(out / pareto_study.TRIALS_FILE, storage, study_name, config)
        plot_pareto(doc, out / pareto_study.PLOT_FILE)
        write_text_atomic(out / pareto_study.TABLE_FILE, table + "\n")
        write_json_atomic(out / pareto_study.JSON_FILE, doc)
        progress = {"sim_s": round(result.sim_s, 3), "wall_s": round(result.wall_s, 2)}
        run.finish(result.status, progress=progress, trials=doc["trials"])
    print(table)
    print(
        f"{result.status}: {len(result.completed)} gaits scored, {len(result.excluded)} "
        f"excluded (fell, realism gate, no progress), {len(result.front)} on the front; "
        f"{result.sim_s:.0f} simulated s, {result.wall_s:.0f} s wall"
    )
    print(f"front: {out / pareto_study.JSON_FILE}, {out / pareto_study.PLOT_FILE}")
    return EXIT_INTERRUPTED if result.status == "interrupted" else 0
