"""``dogzilla-gait analyze``: the thesis' design figures and their numbers.

matplotlib is imported inside :func:`run_analyze`, so ``--help`` and the robot-side
commands never load it; the CLI refuses the command up front, naming the extra, when it
is not installed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Dict

from dogzilla_gait.arguments import add, require_positive
from dogzilla_gait.atomic import write_json_atomic
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.policies.gait_file import SHIPPED_GAITS, load_gait_file
from dogzilla_gait.provenance import git_revision

DEFAULT_GAIT = SHIPPED_GAITS / "thesis.json"
SUMMARY_NAME = "summary.json"


def configure_analyze(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait analyze``."""
    parser.add_argument("--out", required=True, help="directory for the PNGs and summary.json")
    parser.add_argument(
        "--gait",
        default=str(DEFAULT_GAIT),
        help="gait file of the trajectory, gait-diagram and margin figures; its step height "
        "and stroke also set figs. 14-15 (default: configs/gaits/thesis.json)",
    )
    parser.add_argument(
        "--samples", type=int, default=20000, help="joint-angle samples of the workspace figure"
    )
    add(parser, "--seed", "seed of the workspace samples")
    add(parser, "--force", "write into a non-empty --out, replacing files")


def _prepare_out_dir(path: str, force: bool) -> Path:
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ArtifactError(f"{out} exists and is not a directory", "choose another --out")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ArtifactError(
            f"{out} is not empty", "choose a new --out directory, or pass --force to overwrite"
        )
    out.mkdir(parents=True, exist_ok=True)
    return out


def run_analyze(args: argparse.Namespace) -> int:
    """Reproduce the thesis' design figures from the library functions."""
    require_positive("--samples", args.samples)
    from dogzilla_gait.evaluation import figures

    gait = load_gait_file(args.gait)
    out = _prepare_out_dir(args.out, args.force)
    numbers = figures.write_all(out, gait, args.samples, args.seed)
    summary: Dict[str, Any] = {
        "schema_version": 1,
        "kind": "dogzilla-gait/analyze",
        "command": " ".join(["dogzilla-gait"] + sys.argv[1:]),
        "git_revision": git_revision()["commit"],
        "gait_file": str(args.gait),
        "gait": gait.params.to_dict(),
        "sample_period_s": gait.sample_period_s,
    }
    summary.update(numbers)
    write_json_atomic(out / SUMMARY_NAME, summary, overwrite=args.force)
    print(f"analyze: wrote {len(numbers['figures'])} figures and {SUMMARY_NAME} to {out}")
    for name in sorted(numbers["figures"].values()):
        print(f"  {out / name}")
    return 0
