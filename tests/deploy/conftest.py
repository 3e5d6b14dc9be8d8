"""Fixtures of the deploy tests: a virtual robot on a real pty, gait files."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from dogzilla_gait.emulator.pty_emulator import Faults, PtyEmulator
from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla

REPO = Path(__file__).resolve().parents[2]
THESIS_GAIT = REPO / "configs" / "gaits" / "thesis.json"


@pytest.fixture(autouse=True)
def lock_dir(tmp_path, monkeypatch):
    """The port lock files of a test go to its own folder (subprocesses inherit it)."""
    folder = tmp_path / "lock"
    folder.mkdir()
    monkeypatch.setenv("DOGZILLA_LOCK_DIR", str(folder))
    return folder


@pytest.fixture
def emulator():
    """A started emulator without faults; stopped after the test."""
    emu = PtyEmulator()
    emu.start()
    yield emu
    emu.stop()


@pytest.fixture
def make_emulator():
    """Factory of started emulators (with faults, a custom robot); all stopped after."""
    started = []

    def make(robot: VirtualDogzilla = None, **faults) -> PtyEmulator:
        emu = PtyEmulator(robot, Faults(**faults))
        emu.start()
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.stop()


def settle(emu: PtyEmulator, n_frames: int, timeout_s: float = 1.0) -> None:
    """Wait until the emulator thread has parsed at least ``n_frames`` frames."""
    end = time.monotonic() + timeout_s
    while len(emu.received) < n_frames and time.monotonic() < end:
        time.sleep(0.002)


@pytest.fixture
def gait_file(tmp_path):
    """Write a gait file from the thesis example with some fields changed."""

    def write(name: str = "gait.json", **changes) -> Path:
        doc = json.loads(THESIS_GAIT.read_text())
        doc.update(changes)
        path = tmp_path / name
        path.write_text(json.dumps(doc))
        return path

    return write
