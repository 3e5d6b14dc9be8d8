"""``dogzilla-gait export RUN_DIR --out gait.json``: a run's deployable gait file (and,
with ``--policy``, its policy file: :mod:`dogzilla_gait.train.policy_export`).

A policy chooses the gait parameters every cycle; the robot replays one fixed gait per
target speed. The export is the computation training already uses for the run's
``best_gait.json`` (``dogzilla_gait.train.gait_export.export_gait_doc``: run the policy
deterministically at each target speed, average the parameters of its last cycles, and
score the resulting table with the fixed-gait evaluator), written to a path of the user's
choosing, with the model hash and sample period of the gait-file schema.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from dogzilla_gait.arguments import add
from dogzilla_gait.envs import metrics
from dogzilla_gait.errors import ArtifactError, ConfigError
from dogzilla_gait.evaluation.progress import Spinner
from dogzilla_gait.tables import Column, format_table


def configure_export(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait export``."""
    parser.add_argument("run_dir", help="a training run directory")
    parser.add_argument("--out", help="the gait file to write (.json)")
    parser.add_argument(
        "--policy", help="the policy file to write (.npz: the actor and its normalisation)"
    )
    add(
        parser,
        "--target-speed",
        "target speed (m/s) of a table row; repeat for several "
        "(default: the run's evaluation speeds)",
    )
    add(parser, "--model", "which saved policy: best_model.zip, model.zip, or best if there is one")
    add(parser, "--force", "overwrite an existing --out")


def _metric(key: str) -> Any:
    return lambda row: (row.get("metrics") or {}).get(key)


SUMMARY_COLUMNS = (
    Column("target m/s", "target_speed_mps", "{:.3f}"),
    Column("xs mm", "xs_mm", "{:.1f}"),
    Column("xg mm", "xg_mm", "{:.1f}"),
    Column("zm mm", "zm_mm", "{:.1f}"),
    Column("beta", "beta", "{:.2f}"),
    Column("T s", "period_s", "{:.2f}"),
    Column("speed m/s", _metric(metrics.MEAN_SPEED), "{:.3f}"),
    Column("margin mm", _metric(metrics.MARGIN_MEAN), "{:.1f}", 1000.0),
    Column("falls", _metric(metrics.FALLS)),
)


def run_export(args: argparse.Namespace) -> int:
    """Write the deployable gait file (``configs/gaits/*.json``) and/or policy file of a run."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.evaluation.subjects import load_trained_run
    from dogzilla_gait.policies.gait_file import gait_file_from_dict

    if args.out is None and args.policy is None:
        raise ConfigError("export needs --out, --policy or both", "e.g. --out gait.json")
    if args.policy is not None:
        from dogzilla_gait.train.policy_export import check_policy_path, export_policy

        check_policy_path(args.policy, args.force)
    out = Path(args.out or "")
    if args.out is not None:
        if out.suffix.lower() != ".json":
            raise ConfigError(f"--out {out} is not a .json file", "name it e.g. gait.json")
        if out.is_dir():
            raise ArtifactError(f"--out {out} is a directory", "give a file path")
        if out.exists() and not args.force:
            raise ArtifactError(f"{out} exists already", "choose another path or pass --force")
    run_dir = Path(args.run_dir)
    run = load_trained_run(
        run_dir, which=args.model, fix="pass a directory made by `dogzilla-gait train`"
    )
    if args.out is not None:  # before anything is written
        from dogzilla_gait.evaluation.subjects import require_cycle_policy

        require_cycle_policy(run, "export --out")
    if args.policy is not None:  # seconds, before the gait export's evaluations
        export_policy(run, args.policy, force=args.force)
    if args.out is None:
        return 0
    try:
        from dogzilla_gait.train.gait_export import export_gait_doc
    except ImportError as exc:
        raise ConfigError(
            f"export needs dogzilla_gait.train.gait_export ({exc})", "install the train extra"
        ) from None
    config = run.config
    if args.target_speed:
        speeds = tuple(dict.fromkeys(float(v) for v in args.target_speed))
        config = dataclasses.replace(
            config, eval=dataclasses.replace(config.eval, target_speeds_mps=speeds)
        )
    with Spinner(f"exporting {run_dir} at {len(config.eval.target_speeds_mps)} speed(s)"):
        doc = export_gait_doc(
            run.model,
            run.normalizer,
            config,
            source=f"PPO run {run_dir} ({run.which} model), dogzilla-gait export",
        )
    doc.setdefault("metadata", {}).update(
        {"run_dir": str(run_dir), "model": run.which, "seed": getattr(config, "seed", None)}
    )
    gait_file_from_dict(doc, where=str(out))  # what we write must load
    write_json_atomic(out, doc, overwrite=args.force)
    print(f"{run_dir} ({run.which} model): steady-state gait per target speed")
    print(format_table(doc.get("per_speed", []), SUMMARY_COLUMNS))
    print(f"model hash {doc.get('model_hash')}, sample period {doc['sample_period_s']} s")
    print(f"wrote {out}")
    return 0
