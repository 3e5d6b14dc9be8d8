"""``dogzilla-gait train`` (PPO into a run directory) and ``search`` (Optuna per target
speed, or a steering table): the two share the run directory, ``--set``, ``--calibration``
and resume.

Heavy imports (torch, SB3, Optuna, MuJoCo) happen inside ``run_*`` so ``--help`` is fast.
Ctrl-C (SIGINT) asks the running job to stop at the next env step or trial; it then
saves a resumable state and the command exits with 130. A second Ctrl-C aborts at once.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Tuple

from dogzilla_gait.arguments import add
from dogzilla_gait.atomic import undone_on_error
from dogzilla_gait.commands.shared import (
    EXIT_INTERRUPTED,
    add_calibration_argument,
    add_set_argument,
    calibration_overrides,
    command_line,
)
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.train.stop import stop_on_sigint

if TYPE_CHECKING:
    from dogzilla_gait.train.run_dir import RunDir


def configure_train(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait train``."""
    parser.add_argument("--config", help="train config (YAML), e.g. configs/quickstart.yaml")
    add_set_argument(parser, "ppo.n_timesteps=20000")
    parser.add_argument("--out", help="run directory to create (default runs/<config>-<time>)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its model.zip")
    parser.add_argument("--seed", type=int, help="seed (overrides the config's)")
    add_calibration_argument(parser, "train on")
    add(parser, "--no-progress")


def run_train(args: argparse.Namespace) -> int:
    """Train PPO into a run directory (or resume one)."""
    from dogzilla_gait.train import ppo
    from dogzilla_gait.train.stop import StopFlag

    stop = StopFlag()
    config, run_dir = _train_config(args)
    print(f"run directory {run_dir}", flush=True)
    with stop_on_sigint(stop, "saving a resumable checkpoint"):
        record = ppo.train(
            config,
            run_dir,
            command_line(),
            resume=bool(args.resume),
            stop=stop,
            progress=not args.no_progress,
        )
    progress = record.get("progress", {})
    print(
        f"{record['status']}: {progress.get('timesteps')} timesteps, "
        f"{progress.get('sim_s', 0):.0f} simulated s, {progress.get('wall_s', 0):.0f} s wall; "
        f"best held-out reward {progress.get('best_score')}",
        flush=True,
    )
    if (run_dir / "best_gait.json").exists():
        print(f"gait table: {run_dir / 'best_gait.json'}", flush=True)
    else:  # a residual run: its policy acts every tick on its trajectory generator
        print(f"policy file: dogzilla-gait export {run_dir} --policy policy.npz", flush=True)
    if record["status"] == "interrupted":
        print(f"resume with: dogzilla-gait train --resume {run_dir}", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    return 0


def _train_config(args: argparse.Namespace) -> Tuple[Any, Path]:
    """The train config and run directory of ``train`` (a resumed run's own, its
    ``config.yaml`` rewritten when ``--set`` changes it).

    Raises:
        ConfigError: ``--resume`` with ``--config``/``--out``/``--seed``, or neither
            ``--config`` nor ``--resume``.
        ArtifactError: a run to resume that lacks its config, record or model.
    """
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train.artifacts import default_run_dir
    from dogzilla_gait.train.policy import CONFIG_FILE, MODEL_FILE, RUN_FILE
    from dogzilla_gait.train.run_dir import RunDir

    overrides = list(args.overrides) + calibration_overrides(args.calibration, bool(args.resume))
    if args.resume:
        if args.config or args.out or args.seed is not None:
            raise ConfigError(
                "--resume continues a run with its own config, output and seed",
                "drop --config/--out/--seed (use --set ppo.n_timesteps=N to train longer)",
            )
        run = RunDir.reopen(args.resume, command_line(), (CONFIG_FILE, RUN_FILE, MODEL_FILE))
        config = run.load_config(train_config.TrainConfig, overrides)
        if overrides:  # e.g. a longer n_timesteps: the resolved config follows
            run.write_config(config)
        return config, run.path
    if not args.config:
        raise ConfigError(
            "no config given", "pass --config configs/quickstart.yaml (or --resume RUN_DIR)"
        )
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    config = train_config.load(train_config.TrainConfig, args.config, overrides)
    return config, Path(args.out) if args.out else default_run_dir(Path(args.config).stem)


def configure_search(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait search``."""
    parser.add_argument("--config", help="search config (YAML), e.g. configs/search.yaml")
    add_set_argument(parser, "search.sampler=tpe")
    parser.add_argument("--out", help="output directory to create (default runs/<config>-<time>)")
    parser.add_argument(
        "--resume", action="store_true", help="continue the studies of an existing --out"
    )
    parser.add_argument("--storage", help="Optuna RDB URL (default: sqlite:///OUT/search.db)")
    parser.add_argument("--study", help="study-name prefix (default: the config's search.study)")
    parser.add_argument(
        "--trials", type=int, help="completed trials per study (default: the config's)"
    )
    add_calibration_argument(parser, "search on")
    add(parser, "--no-progress")


def run_search(args: argparse.Namespace) -> int:
    """Optuna search per target speed; writes best_gait.json (a ``steer:`` config: the
    steering table, :mod:`dogzilla_gait.train.steer_search`)."""
    from dogzilla_gait.train import search, steer_search
    from dogzilla_gait.train.run_dir import RunDir
    from dogzilla_gait.train.storage import safe_url

    if args.config and not args.resume and steer_search.is_steer_config(args.config):
        return _run_steer_search(args)
    resumed, config, out, storage = _search_config(args)
    if args.trials is not None and args.trials < 1:
        raise ConfigError("--trials must be at least 1", "e.g. --trials 40")
    if not storage:
        storage = f"sqlite:///{(out / search.DB_FILE).resolve()}"
    prefix = (
        args.study or (resumed.record.get("study_prefix") if resumed else None)
    ) or config.search.study
    n_trials = args.trials or config.search.n_trials
    # A new search whose storage or studies refuse it leaves no folder behind.
    with contextlib.nullcontext() if resumed else undone_on_error(out):
        run = resumed or RunDir.create(
            out, config, command_line(), storage=safe_url(storage), study_prefix=prefix
        )
        opened = search.open_search(config, storage, prefix)
    print(
        f"search directory {out}; storage {safe_url(storage)}; studies {prefix}-v*",
        flush=True,
    )
    with run.stopping("stopping after this trial") as stop:
        result = search.run_search(
            config,
            out,
            run.record,
            opened,
            prefix,
            n_trials,
            stop=stop,
            progress=not args.no_progress,
        )
    for b in result.best:
        p = b["params"]
        print(
            f"V_ref {b['target_speed_mps']:.3f} m/s: best trial {b['trial']} "
            f"value {b['value']:.4f} (xs {p.xs_mm:.1f} xg {p.xg_mm:.1f} zm {p.zm_mm:.1f} mm, "
            f"beta {p.beta:.3f}, T {p.period_s:.2f} s)"
        )
    print(
        f"{result.status}: {result.sim_s:.0f} simulated s, {result.wall_s:.0f} s wall", flush=True
    )
    if result.best:
        print(f"gait table: {result.gait_path}")
    if result.status == "interrupted":
        print(f"resume with: dogzilla-gait search --resume --out {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _search_config(
    args: argparse.Namespace,
) -> Tuple[Optional[RunDir], Any, Path, Optional[str]]:
    """The run directory a search resumes (None for a new one), its config, its output
    directory and the storage URL given or recorded (None: the default SQLite file).

    Raises:
        ConfigError: ``--resume`` without ``--out``, a recorded storage whose password is
            not stored, or no ``--config`` for a new search.
        ArtifactError: a search to resume that lacks its config or record.
    """
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train import study_config
    from dogzilla_gait.train.artifacts import default_run_dir
    from dogzilla_gait.train.run_dir import RunDir

    overrides = list(args.overrides) + calibration_overrides(args.calibration, bool(args.resume))
    if not args.resume:
        if not args.config:
            raise ConfigError("no config given", "pass --config configs/search.yaml")
        config = train_config.load(study_config.SearchConfig, args.config, overrides)
        out = Path(args.out) if args.out else default_run_dir(Path(args.config).stem)
        return None, config, out, args.storage
    if not args.out:
        raise ConfigError(
            "--resume needs --out DIR", "pass the directory of the search to continue"
        )
    run = RunDir.reopen(args.out, command_line(), fix="pass a directory made by `search`")
    config = run.load_config(study_config.SearchConfig, overrides)
    storage = args.storage or run.record.get("storage")
    if storage and "***" in storage:  # run.json keeps no passwords
        raise ConfigError(
            f"{run.path} used the storage {storage}, whose password is not stored",
            "pass --storage with the full URL again",
        )
    return run, config, run.path, storage


def _run_steer_search(args: argparse.Namespace) -> int:
    """``search --config`` with a ``steer:`` section: the steering table into a new folder.

    Raises:
        ConfigError: ``--storage``/``--study`` (its studies live in memory), a bad config or
            ``--trials`` below 1, before any folder is made.
    """
    from dogzilla_gait.train.artifacts import default_run_dir
    from dogzilla_gait.train.steer_search import load_steer_config, run_steer_search

    if args.storage or args.study:
        raise ConfigError(
            "a steering search keeps its studies in memory", "drop --storage and --study"
        )
    overrides = list(args.overrides) + calibration_overrides(args.calibration, False)
    if args.trials is not None:
        if args.trials < 1:
            raise ConfigError("--trials must be at least 1", "e.g. --trials 40")
        overrides.append(f"steer.n_trials={args.trials}")
    config = load_steer_config(args.config, overrides)
    out_dir = Path(args.out) if args.out else default_run_dir(Path(args.config).stem)
    with undone_on_error(out_dir):
        result = run_steer_search(config, out_dir, command_line(), not args.no_progress)
    print(
        f"steering table {result.table_path}: {result.nodes} nodes ({result.searched} "
        f"searched, the rest mirrored), {result.unreachable} unreachable; "
        f"{result.wall_s:.0f} s wall; summary {result.summary_path}",
        flush=True,
    )
    return 0
