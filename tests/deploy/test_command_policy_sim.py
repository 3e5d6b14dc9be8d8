"""The command policy through the wire (``deploy --policy`` into ``emulate --pty --sim``):
the 1 m square the steering table walks, on flat ground and uphill with a payload.

The policy is trained here with ``configs/commands.yaml`` (about 13 min on 2 cores) and
exported, unless ``DOGZILLA_COMMAND_POLICY`` names an exported ``policy.npz``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from test_steer_sim import SEARCHED_TABLE, judged, square_ends

from tests.train.conftest import cli

pytest.importorskip("mujoco")

SQUARE_SLACK_M = 0.05  # the policy's square may end this much farther out than the table's
SQUARE_WALKS = 3


@pytest.fixture(scope="module")
def command_policy(tmp_path_factory):
    """An exported command policy: the one the environment names, or one trained here."""
    named = os.environ.get("DOGZILLA_COMMAND_POLICY")
    if named:
        return Path(named)
    run = tmp_path_factory.mktemp("commands") / "run"
    cli("train", "--config", "configs/commands.yaml", "--out", str(run), timeout=3600)
    policy = run.parent / "policy.npz"
    cli("export", str(run), "--policy", str(policy))
    return policy


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.timeout(3 * 3600)
def test_the_policys_square_ends_as_near_its_start_as_the_tables(tmp_path, command_policy):
    # one walk of either ends 0.015 m or so from another: the means of a few are compared
    ends = {"table": [], "policy": []}
    for k in range(SQUARE_WALKS):
        _, table_summary, table_m, _ = square_ends(tmp_path / f"table-{k}", table=SEARCHED_TABLE)
        result, summary, policy_m, _ = square_ends(
            tmp_path / f"policy-{k}", source=("--policy", str(command_policy))
        )
        judged(result, summary)
        assert table_summary["falls"] == 0
        ends["table"].append(table_m)
        ends["policy"].append(policy_m)
    table_m, policy_m = (float(np.mean(v)) for v in (ends["table"], ends["policy"]))
    print(f"1 m square, mean of {SQUARE_WALKS} walks: the policy ends {policy_m:.3f} m from "
          f"its start ({ends['policy']}), the table {table_m:.3f} m ({ends['table']})")  # fmt: skip
    assert policy_m <= table_m + SQUARE_SLACK_M


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.timeout(3 * 3600)
def test_the_policy_walks_the_square_uphill_with_a_payload_without_a_fall(tmp_path, command_policy):
    result, summary, ends_m, _ = square_ends(
        tmp_path,
        ("--slope-deg", "6", "--payload-g", "150"),
        source=("--policy", str(command_policy)),
    )
    judged(result, summary)  # no fall
    print(f"1 m square uphill, 150 g: ends {ends_m:.3f} m from its start, no fall")
