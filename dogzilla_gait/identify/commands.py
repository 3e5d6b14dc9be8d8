"""``dogzilla-gait fit``: a calibration file from the logs of ``dogzilla-gait calibrate``.

The logs say what they hold (their header's ``kind``); kinematic logs give the file's
``kinematics`` section (:mod:`dogzilla_gait.identify.kinematics`). The section is merged
into ``--out`` atomically: other sections of an existing file are kept.
"""

from __future__ import annotations

import argparse

from dogzilla_gait.identify.kinematics import DEFAULT_MAX_RMS_STEPS


def configure_fit(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``fit``."""
    parser.add_argument("logs", nargs="+", metavar="DIR", help="folders calibrate wrote")
    parser.add_argument(
        "--out", required=True, metavar="calibration.json", help="calibration file (merged)"
    )
    parser.add_argument(
        "--max-rms-steps",
        type=float,
        default=DEFAULT_MAX_RMS_STEPS,
        help="refuse a fit whose residual RMS exceeds this many read-back byte steps",
    )


def run_fit(args: argparse.Namespace) -> int:
    """Fit, print the table, merge the section into ``--out``."""
    from dogzilla_gait.identify.kinematics import (
        fit_kinematics,
        fit_table,
        load_kinematic_logs,
        with_report,
    )
    from dogzilla_gait.policies.calibration import merge_kinematics

    pairs = load_kinematic_logs(args.logs)
    fit = fit_kinematics(pairs, max_rms_steps=args.max_rms_steps)
    kin = with_report(fit, pairs.sources, pairs.firmware)
    for line in fit_table(fit):
        print(line)
    merge_kinematics(args.out, kin)
    print(f"wrote the kinematics section of {args.out}; deploy with --calibration {args.out}")
    return 0
