"""Sub-commands of the training part: ``train``, ``search`` and ``bench optimizers``.

Heavy imports (torch, SB3, Optuna, MuJoCo) happen inside ``run_*`` so ``--help`` is fast.
Ctrl-C (SIGINT) asks the running job to stop at the next env step or trial; it then
saves a resumable state and the command exits with 130. A second Ctrl-C aborts at once.
"""

from __future__ import annotations

import argparse
import contextlib
import shlex
import sys
from pathlib import Path
from typing import List, Optional

from dogzilla_gait.arguments import add
from dogzilla_gait.atomic import undone_on_error
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.train.stop import stop_on_sigint

EXIT_INTERRUPTED = 130


def command_line() -> str:
    """The command as typed (shell-quoted), for the run record."""
    return " ".join(shlex.quote(a) for a in ["dogzilla-gait", *sys.argv[1:]])


def add_set_argument(parser: argparse.ArgumentParser, example: str) -> None:
    """The repeatable ``--set KEY=VALUE`` config override every config command takes."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override a config key, e.g. --set {example} (repeatable)",
    )


def add_calibration_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--calibration F``: the model of this robot (the env's ``calibration``)."""
    parser.add_argument(
        "--calibration",
        metavar="F.json",
        help=f"{what} the model of this robot (a file from dogzilla-gait fit; sets"
        " env.calibration): the model hash names it, randomised worlds centre on it",
    )


def calibration_overrides(calibration: Optional[str], resuming: bool) -> List[str]:
    """``--calibration F`` as the config override ``env.calibration=F`` (the file checked).

    Raises:
        ConfigError: with a resumed run (it keeps the model it started on), or a file that
            is not a calibration.
    """
    if not calibration:
        return []
    if resuming:
        raise ConfigError(
            "--calibration with --resume: a resumed run keeps the model it started on",
            "drop --calibration, or start a new run with it",
        )
    from dogzilla_gait.policies.calibration import load_calibration

    load_calibration(calibration)  # a bad file: one line, before any folder is made
    return [f"env.calibration={Path(calibration).resolve()}"]


# --------------------------------------------------------------------------------------
# train
# --------------------------------------------------------------------------------------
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
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train import ppo
    from dogzilla_gait.train.artifacts import require_resumable
    from dogzilla_gait.train.policy import CONFIG_FILE
    from dogzilla_gait.train.stop import StopFlag

    overrides = list(args.overrides) + calibration_overrides(args.calibration, bool(args.resume))
    if args.resume:
        if args.config or args.out or args.seed is not None:
            raise ConfigError(
                "--resume continues a run with its own config, output and seed",
                "drop --config/--out/--seed (use --set ppo.n_timesteps=N to train longer)",
            )
        run_dir = require_resumable(args.resume, (CONFIG_FILE,))
        config = train_config.load(train_config.TrainConfig, run_dir / CONFIG_FILE, overrides)
        if overrides:  # e.g. a longer n_timesteps: the resolved config follows
            from dogzilla_gait.config import to_plain
            from dogzilla_gait.train.artifacts import write_yaml_atomic

            write_yaml_atomic(run_dir / CONFIG_FILE, to_plain(config))
    else:
        if not args.config:
            raise ConfigError(
                "no config given", "pass --config configs/quickstart.yaml (or --resume RUN_DIR)"
            )
        if args.seed is not None:
            overrides.append(f"seed={args.seed}")
        config = train_config.load(train_config.TrainConfig, args.config, overrides)
        from dogzilla_gait.train.artifacts import default_run_dir

        run_dir = Path(args.out) if args.out else default_run_dir(Path(args.config).stem)
    stop = StopFlag()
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


# --------------------------------------------------------------------------------------
# search
# --------------------------------------------------------------------------------------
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
    from dogzilla_gait.train import steer_search

    if args.config and not args.resume and steer_search.is_steer_config(args.config):
        if args.storage or args.study:
            raise ConfigError(
                "a steering search keeps its studies in memory", "drop --storage and --study"
            )
        overrides = list(args.overrides) + calibration_overrides(args.calibration, False)
        return steer_search.run_steer_command(
            args.config, overrides, args.out, args.trials, not args.no_progress, command_line()
        )
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train import search, study_config
    from dogzilla_gait.train.artifacts import default_run_dir, read_json, require_resumable
    from dogzilla_gait.train.policy import CONFIG_FILE, RUN_FILE
    from dogzilla_gait.train.stop import StopFlag
    from dogzilla_gait.train.storage import safe_url

    overrides = list(args.overrides) + calibration_overrides(args.calibration, bool(args.resume))
    if args.resume:
        if not args.out:
            raise ConfigError(
                "--resume needs --out DIR", "pass the directory of the search to continue"
            )
        out = require_resumable(args.out, (CONFIG_FILE,), "pass a directory made by `search`")
        config = train_config.load(study_config.SearchConfig, out / CONFIG_FILE, overrides)
        record = read_json(out / RUN_FILE, "run record")
        storage = args.storage or record.get("storage")
        if storage and "***" in storage:  # run.json keeps no passwords
            raise ConfigError(
                f"{out} used the storage {storage}, whose password is not stored",
                "pass --storage with the full URL again",
            )
    else:
        if not args.config:
            raise ConfigError("no config given", "pass --config configs/search.yaml")
        config = train_config.load(study_config.SearchConfig, args.config, overrides)
        out = Path(args.out) if args.out else default_run_dir(Path(args.config).stem)
        storage = args.storage
    if args.trials is not None and args.trials < 1:
        raise ConfigError("--trials must be at least 1", "e.g. --trials 40")
    if not storage:
        storage = f"sqlite:///{(out / search.DB_FILE).resolve()}"
    prefix = (
        args.study or (record.get("study_prefix") if args.resume else None) or config.search.study
    )
    n_trials = args.trials or config.search.n_trials
    # A new search whose storage or studies refuse it leaves no folder behind.
    with contextlib.nullcontext() if args.resume else undone_on_error(out):
        record = search.start_search_dir(config, out, args.resume, command_line(), storage, prefix)
        opened = search.open_search(config, storage, prefix)
    print(
        f"search directory {out}; storage {safe_url(storage)}; studies {prefix}-v*",
        flush=True,
    )
    stop = StopFlag()
    with stop_on_sigint(stop, "stopping after this trial"):
        result = search.run_search(
            config, out, record, opened, prefix, n_trials, stop=stop, progress=not args.no_progress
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


# --------------------------------------------------------------------------------------
# bench optimizers
# --------------------------------------------------------------------------------------
def configure_bench_optimizers(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench optimizers``."""
    parser.add_argument(
        "--budget",
        type=float,
        default=6000.0,
        metavar="SIM_SECONDS",
        help="simulated seconds each method may consume (default 6000)",
    )
    add(parser, "--json", "write the table (and every metric) to this JSON file")
    parser.add_argument("--out", help="directory for the methods' runs (default runs/bench-<time>)")
    for method, label in (("ppo", "PPO"), ("search", "search")):  # the configs they start from
        parser.add_argument(
            f"--{method}-config",
            default=f"configs/{method}.yaml",
            help=f"{label} config (default %(default)s)",
        )
    add(parser, "--baseline")
    parser.add_argument(
        "--methods", default="baseline,ppo,cmaes,random", help="comma-separated subset"
    )
    add(parser, "--episodes", "held-out episodes per speed", default=2)
    add(
        parser,
        "--randomize",
        "train, search and evaluate every method in randomised worlds (friction, "
        "masses, servo gains, latency drawn per episode; search trials on varying seeds)",
    )
    add(parser, "--seed", "seed of every method")
    add(parser, "--no-progress", "no progress bars")


def run_bench_optimizers(args: argparse.Namespace) -> int:
    """PPO, CMA-ES, random search and the baseline at one simulated-time budget."""
    from dogzilla_gait.train import bench

    request = bench.OptimizerBenchRequest(
        budget_sim_s=args.budget,
        episodes=args.episodes,
        json_path=args.json,
        out=args.out,
        ppo_config=args.ppo_config,
        search_config=args.search_config,
        baseline=args.baseline,
        methods=args.methods,
        randomize=args.randomize,
        seed=args.seed,
        progress=not args.no_progress,
    )
    return bench.run(request, command_line())
