"""The slow tier runs only when asked for: a file's tests alone answer in minutes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FILE = "tests/identify/test_fit_servos.py"
SLOW = "test_self_consistency_fit_recovers_servos_its_own_replay_made"


def collected(*args: str) -> list:
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                          "-p", "no:cacheprovider", *args], capture_output=True, text=True,
                         cwd=str(REPO), timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    return [line for line in out.stdout.splitlines() if "::" in line]


@pytest.mark.parametrize(
    "args, slow_ones",
    [
        ((FILE,), 0),
        ((FILE, "-m", "slow"), 3),
        ((f"{FILE}::{SLOW}",), 3),
        ((FILE, "-m", "not slow"), 0),
    ],  # fmt: skip
)
def test_slow_tests_are_collected_only_when_the_run_names_them(args, slow_ones):
    ids = collected(*args)
    assert sum(SLOW in i for i in ids) == slow_ones
    if args in ((FILE,), (FILE, "-m", "not slow")):  # the rest of the file stays
        assert any("test_hops_move_the_delay" in i for i in ids)
