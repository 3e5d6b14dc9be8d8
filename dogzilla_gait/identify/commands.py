"""``dogzilla-gait fit``: a calibration file from the logs of ``dogzilla-gait calibrate``.

The logs say what they hold (their header's ``kind``); kinematic logs give the file's
``kinematics`` section (:mod:`dogzilla_gait.identify.kinematics`). The section is merged
into ``--out`` atomically: other sections of an existing file are kept.
"""

from __future__ import annotations

import argparse
from typing import Any, List, Tuple


def configure_fit(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``fit``."""
    parser.add_argument("logs", nargs="+", metavar="DIR", help="folders calibrate wrote")
    parser.add_argument(
        "--out", required=True, metavar="calibration.json", help="calibration file (merged)"
    )
    parser.add_argument(
        "--max-rms-steps",
        type=float,
        help="refuse a fit whose residual RMS exceeds this many read-back byte steps"
        " (default 1.0; the byte rounding alone gives 0.29)",
    )


def run_fit(args: argparse.Namespace) -> int:
    """Fit, print the table, merge the section into ``--out``."""
    from dogzilla_gait.identify.kinematics import (
        DEFAULT_MAX_RMS_STEPS,
        fit_kinematics,
        fit_table,
        load_kinematic_logs,
        with_report,
    )
    from dogzilla_gait.policies.calibration import merge_kinematics

    pairs = load_kinematic_logs(args.logs)
    limit = DEFAULT_MAX_RMS_STEPS if args.max_rms_steps is None else args.max_rms_steps
    fit = fit_kinematics(pairs, max_rms_steps=limit)
    kin = with_report(fit, pairs.sources, pairs.firmware)
    for line in fit_table(fit):
        print(line)
    merge_kinematics(args.out, kin)
    print(f"wrote the kinematics section of {args.out}; deploy with --calibration {args.out}")
    return 0


# ---------------------------------------------------------------------------------------
# bench kinematics: recovery of hidden truths
# ---------------------------------------------------------------------------------------
def configure_bench_kinematics(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bench kinematics``."""
    parser.add_argument(
        "--wire",
        action="store_true",
        help="run calibrate's session through a pty emulator of each truth (real time)",
    )
    parser.add_argument(
        "--sim", action="store_true", help="with --wire: the emulator's body is MuJoCo, lifted"
    )
    parser.add_argument(
        "--grid", type=int, nargs=3, default=[4, 3, 4], metavar=("NX", "NY", "NZ"),
        help="calibration grid (default 4 3 4, calibrate's default)",
    )  # fmt: skip


def run_bench_kinematics(args: argparse.Namespace) -> int:
    """Fit every bench truth and print truth, recovered value and error per parameter."""
    import numpy as np

    from dogzilla_gait.deploy.calibrate import plan_kinematics
    from dogzilla_gait.errors import ConfigError
    from dogzilla_gait.identify.kinematics import (
        BENCH_TRUTHS,
        fit_kinematics,
        simulate_pairs,
    )

    if args.sim and not args.wire:
        raise ConfigError("--sim needs --wire", "add --wire, or drop --sim")
    plan = plan_kinematics(args.grid)
    how = "pty emulator" + (" (MuJoCo, lifted)" if args.sim else "") if args.wire else "no wire"
    print(f"{plan.n_poses} poses per session, pairs through the vendor byte maps; {how}")
    print("| truth | L1, L2, L3 (mm) | offsets (deg) | signs | fitted L1, L2, L3 | fitted offsets "
          "| signs | max error |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    worst = [0.0, 0.0]
    for name, truth in BENCH_TRUTHS:
        pairs = _session_pairs(truth, plan, args.sim) if args.wire else None
        if pairs is None:
            pairs = simulate_pairs(truth, plan.poses_mm)
        k = fit_kinematics(pairs).kinematics
        lengths = [(truth.l1_mm, k.l1_mm), (truth.l2_mm, k.l2_mm), (truth.l3_mm, k.l3_mm)]
        offsets = list(zip(truth.servo_offset_deg, k.servo_offset_deg))
        err_mm = max(abs(b - a) for a, b in lengths)
        err_deg = max(abs(b - a) for a, b in offsets)
        worst = [max(worst[0], err_mm), max(worst[1], err_deg)]

        def cells(pairs_: List[Tuple[float, float]], i: int) -> str:
            return ", ".join(f"{p[i]:.2f}" for p in pairs_)

        def signs(values: Any) -> str:
            return " ".join("+" if v > 0 else "-" for v in values)

        exact = "" if np.array_equal(k.servo_sign, truth.servo_sign) else " (WRONG)"
        print(
            f"| {name} | {cells(lengths, 0)} | {cells(offsets, 0)} | {signs(truth.servo_sign)} "
            f"| {cells(lengths, 1)} | {cells(offsets, 1)} | {signs(k.servo_sign)}{exact} "
            f"| {err_mm:.2f} mm, {err_deg:.2f} deg |"
        )
    print(f"worst error: {worst[0]:.2f} mm, {worst[1]:.2f} deg")
    return 0


def _session_pairs(truth: Any, plan: Any, sim: bool) -> Any:
    """Run calibrate's session on a pty emulator of ``truth``; the pairs of its log."""
    import io
    import tempfile
    from pathlib import Path

    from dogzilla_gait.deploy.calibrate import (
        LOG_KIND,
        LOG_NAME,
        LOG_SCHEMA_VERSION,
        run_kinematics,
    )
    from dogzilla_gait.deploy.driver import Dogzilla
    from dogzilla_gait.deploy.emulator import PtyEmulator, VirtualDogzilla, make_body
    from dogzilla_gait.identify.kinematics import load_kinematic_logs
    from dogzilla_gait.policies.calibration import Calibration

    sim_body = None
    if sim:
        from dogzilla_gait.envs.emulated_body import SimBody

        sim_body = SimBody
    body = make_body(
        "sim" if sim else "kinematic", Calibration(truth), lifted=True, sim_body=sim_body
    )
    header = {"type": "header", "schema_version": LOG_SCHEMA_VERSION, "kind": LOG_KIND}
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / LOG_NAME
        buffer = io.StringIO()
        with PtyEmulator(VirtualDogzilla(body)) as emu, Dogzilla(emu.path) as dog:
            run_kinematics(dog, plan, buffer, header)
        log.write_text(buffer.getvalue())
        return load_kinematic_logs([folder])
