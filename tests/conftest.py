"""Test-wide settings: headless rendering before anything imports MuJoCo."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

# A slow test (a long fit or real-time walk) may take this long before it is failed.
SLOW_TIMEOUT_S = 1800


def pytest_collection_modifyitems(config, items):
    """Give slow tests the longer timeout, unless they set their own; leave them out of a
    run whose ``-m`` does not name the slow tier nor the test itself (some take hours:
    `make test-all` or ``-m slow`` runs them), so that ``pytest tests/FILE.py`` answers in
    minutes."""
    asked = "slow" in (config.getoption("markexpr") or "")
    named = ["::" + arg.split("::", 1)[1] for arg in config.args if "::" in arg]
    left_out = []
    for item in items:
        if not item.get_closest_marker("slow"):
            continue
        if not asked and not any(name in item.nodeid for name in named):
            left_out.append(item)
        elif not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))
    if left_out:
        config.hook.pytest_deselected(items=left_out)
        items[:] = [item for item in items if item not in left_out]
