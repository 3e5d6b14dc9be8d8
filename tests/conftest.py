"""Test-wide settings: headless rendering before anything imports MuJoCo."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

# A slow test (a long fit or real-time walk) may take this long before it is failed.
SLOW_TIMEOUT_S = 1800


def pytest_collection_modifyitems(items):
    """Give slow tests the longer timeout, unless they set their own."""
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))
