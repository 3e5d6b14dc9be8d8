"""``dogzilla-gait drive``: steer the robot from the keyboard, with a steering table
(``--table``) or a command policy (``--policy``).

:func:`run_drive` turns the command line into a
:class:`~dogzilla_gait.deploy.replay.request.DeployRequest` and hands it, with the terminal
the keys come from, to :func:`~dogzilla_gait.deploy.steering.drive.drive` (the table) or
:func:`~dogzilla_gait.deploy.command_loop.drive.drive_policy` (the policy). Robot-side:
numpy, pyserial and :mod:`dogzilla_gait.policies` only.
"""

from __future__ import annotations

import argparse
import sys

from dogzilla_gait.arguments import add
from dogzilla_gait.deploy.replay.plan import DEFAULT_RAMP_S
from dogzilla_gait.deploy.replay.request import DeployRequest
from dogzilla_gait.deploy.steering.keys import HELP
from dogzilla_gait.errors import ConfigError

WHICH_FIX = "pass --table TABLE.json (a steering table) or --policy POLICY.npz (a command policy)"


def configure_drive(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``drive``."""
    parser.epilog = HELP
    parser.add_argument(
        "gait", metavar="TABLE.json", nargs="?", help="steering table (the same as --table)"
    )
    parser.add_argument(
        "--table", metavar="TABLE.json", help="steering table (gait file version 2)"
    )
    parser.add_argument(
        "--policy",
        metavar="POLICY.npz",
        help="command policy (DogzillaCommand-v0): the keys set its command",
    )
    add(parser, "--port")
    parser.add_argument("--period", type=float, help="sample period, s (default: the table's)")
    parser.add_argument("--ramp", type=float, default=DEFAULT_RAMP_S, help="ramp in/out, s")
    parser.add_argument(
        "--settle", type=float, default=DeployRequest.settle_s, help="wait after the stand, s"
    )
    add(parser, "--min-battery", default=DeployRequest.min_battery_pct)
    parser.add_argument(
        "--allow-model-mismatch",
        action="store_true",
        help="drive a table (or policy) of another model",
    )
    parser.add_argument(
        "--link-timeout", type=float, help="stop when the robot is silent this long, s"
    )
    add(parser, "--timeout")
    parser.add_argument(
        "--calibration", metavar="F.json", help="this robot's leg geometry and servo zero"
    )
    parser.add_argument(
        "--no-heading-hold",
        dest="heading_hold",
        action="store_false",
        help="do not correct the yaw rate from the IMU yaw (a table's commanded heading is"
        " held by default; a command policy observes the heading error itself)",
    )


def which_drive(positional: str, table: str, policy: str) -> str:
    """The table (or "" with a policy) of ``drive``'s arguments: exactly one of a table
    (``TABLE.json`` or ``--table``) and ``--policy``.

    Raises:
        ConfigError: both, neither, or the table given twice.
    """
    if positional and table:
        raise ConfigError(
            f"two tables: {positional} and --table {table}", "give the table once: --table"
        )
    table = positional or table
    if table and policy:
        raise ConfigError(
            f"--table {table} and --policy {policy} are exclusive: drive steers one", WHICH_FIX
        )
    if not (table or policy):
        raise ConfigError("drive needs a steering table or a command policy", WHICH_FIX)
    return table


def run_drive(args: argparse.Namespace) -> int:
    """Check the table's grid or the policy, then drive from the keyboard."""
    table = which_drive(args.gait or "", args.table or "", args.policy or "")
    request = DeployRequest(
        gait=table, policy=args.policy, port=args.port, period_s=args.period,
        ramp_s=args.ramp, settle_s=args.settle, min_battery_pct=args.min_battery,
        allow_model_mismatch=args.allow_model_mismatch, link_timeout_s=args.link_timeout,
        timeout_s=args.timeout, calibration=args.calibration, heading_hold=args.heading_hold,
    )  # fmt: skip
    if table:
        from dogzilla_gait.deploy.steering.drive import drive

        return drive(request, sys.stdin.fileno())
    from dogzilla_gait.deploy.command_loop.drive import drive_policy

    return drive_policy(request, sys.stdin.fileno())
