"""``dogzilla-gait tune`` (PPO hyperparameters on short runs) and ``study show`` (what a
shared Optuna study holds).

Workers on any machine join one Optuna study by storage URL (PostgreSQL for several
machines; an SQLite file for one)::

    dogzilla-gait search --config configs/search.yaml --storage postgresql://... --study S
    dogzilla-gait tune   --config configs/tune.yaml   --storage postgresql://... --study T
    dogzilla-gait study show --storage postgresql://... --study S
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from dogzilla_gait.arguments import add
from dogzilla_gait.atomic import undone_on_error
from dogzilla_gait.commands.shared import EXIT_INTERRUPTED, add_set_argument, command_line
from dogzilla_gait.errors import ConfigError


def configure_tune(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait tune``."""
    parser.add_argument("--config", default="configs/tune.yaml", help="tune config (YAML)")
    add_set_argument(parser, "tune.n_timesteps=2000")
    parser.add_argument("--out", help="this worker's directory (default runs/tune-<time>-<pid>)")
    parser.add_argument("--storage", help="Optuna RDB URL (default: SQLite in --out)")
    parser.add_argument("--study", help="study name (default: the config's tune.study)")
    parser.add_argument("--trials", type=int, help="completed trials the study should reach")


def run_tune(args: argparse.Namespace) -> int:
    """Tune PPO hyperparameters on short runs; write best_ppo.yaml."""
    from dogzilla_gait.train.run_dir import RunDir
    from dogzilla_gait.train.storage import safe_url
    from dogzilla_gait.train.tune import BEST_CONFIG_FILE, load_tune_config, open_tune_study
    from dogzilla_gait.train.tune import run_tune as tune

    config = load_tune_config(args.config, args.overrides)
    if args.trials is not None and args.trials < 1:
        raise ConfigError("--trials must be at least 1", "e.g. --trials 20")
    out = Path(args.out or f"runs/tune-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}")
    storage = args.storage or f"sqlite:///{(out / 'tune.db').resolve()}"
    name = args.study or config.tune.study
    n_trials = args.trials or config.tune.n_trials
    with undone_on_error(out):  # a storage or study that refuses the worker leaves no folder
        run = RunDir.create(
            out, config, command_line(), calibration=False, storage=safe_url(storage), study=name
        )
        study = open_tune_study(config, storage, name)
    print(f"tune: study {name} on {safe_url(storage)}, {n_trials} trials, worker dir {out}")
    with run.stopping("stopping after the current trial") as stop:
        summary = tune(config, out, study, n_trials, command_line(), stop=stop)
    run.finish(summary["status"], summary={k: v for k, v in summary.items() if k != "status"})
    if "best_trial" in summary:
        print(
            f"tune: best trial {summary['best_trial']} score {summary['best_value']:.4f}: "
            f"{summary['best_params']}\n  ready config: {out / BEST_CONFIG_FILE}"
        )
    return EXIT_INTERRUPTED if summary["status"] == "interrupted" else 0


def configure_study(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait study``."""
    parser.add_argument("action", choices=["show"], help="what to do with the study")
    parser.add_argument("--storage", required=True, help="Optuna RDB URL")
    parser.add_argument("--study", required=True, help="study name (a search's NAME-v* too)")
    add(parser, "--json", "write the summaries as JSON")
    parser.add_argument("--gait-out", help="write the best gaits as a gait file (search)")
    add(parser, "--force", "overwrite --json/--gait-out")


def run_study(args: argparse.Namespace) -> int:
    """Print (and optionally write) what a shared study holds, from any machine."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.policies.gait_file import GaitFile
    from dogzilla_gait.train import studies
    from dogzilla_gait.train.storage import make_storage

    if args.storage.startswith("sqlite"):  # else SQLite makes an empty database file
        from sqlalchemy.engine import make_url

        database = make_url(args.storage).database
        if not database or not os.path.isfile(database):
            raise ConfigError(
                f"no SQLite database at {database or '(in memory)'}",
                "give the search.db of a run, e.g. --storage sqlite:///runs/NAME/search.db",
            )
    storage = make_storage(args.storage, heartbeat_interval_s=60, grace_period_s=None, max_retry=0)
    summaries = studies.show(storage, args.study)
    print(studies.format_summaries(summaries))
    if args.json:
        write_json_atomic(args.json, {"studies": summaries}, overwrite=args.force)
    table = studies.gait_table(summaries)
    if args.gait_out:
        if not table:
            raise ConfigError(f"study {args.study} holds no gait", "use a search study")
        first = next(s for s in summaries if s.get("best_gait"))
        gait = GaitFile(
            params=table[0][1],
            model_hash=first.get("model_hash"),
            sample_period_s=first.get("sample_period_s") or 0.02,
            per_speed=tuple(table),
            source=f"best trials of study {args.study} ({studies.safe(args.storage)})",
        )
        write_json_atomic(args.gait_out, gait.to_dict(), overwrite=args.force)
        print(f"wrote {args.gait_out}")
    return 0
