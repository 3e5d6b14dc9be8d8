"""``dogzilla-gait drive`` through a pseudo-terminal: scripted keys, the emulator's frames."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import termios
import time

import numpy as np
import pytest
from conftest import REPO, THESIS_GAIT
from test_deploy_cli import run_cli, start_emulator, stop_process
from test_steer_schedule import write_table

from dogzilla_gait.deploy.steering.cycles import Changes
from dogzilla_gait.deploy.steering.drive import DriveCommands, check_grid, zero_node
from dogzilla_gait.deploy.steering.keys import parse_keys, read_keys
from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.policies.command_table import load_steering
from dogzilla_gait.policies.kinematics import LEGS
from dogzilla_gait.policies.steer import Twist

STOP_AND_STAND = [registers.VX, registers.VY, registers.MARK_TIME, registers.VYAW, registers.STAND]


def test_keys_are_parsed_from_what_a_terminal_sends():
    assert parse_keys(b"ww \x1b[A\x1b[D\x1b[Cq\x03x") == [
        "w",
        "w",
        " ",
        "up",
        "left",
        "right",
        "q",
        "\x03",
    ]


def test_keys_move_the_target_one_node_and_the_command_follows_one_node_a_cycle(tmp_path):
    table = load_steering(write_table(tmp_path / "table.json"))
    changes = Changes(table.gait_for, table.sample_period_s)
    commands = DriveCommands(table, changes)
    assert commands.twist(commands.node) == Twist(0, 0, 0)
    for key in "wa":
        commands.press(key)
    assert commands.twist(commands.target) == Twist(0.1, 0.0, 0.5)
    gait = commands.first()
    seen = []
    for _ in range(3):
        gait = commands(gait)
        seen.append(gait.twist)
    # one node per cycle (vx first: both steps close the gap by one), then it holds
    assert seen[1] == Twist(0.1, 0.0, 0.5) and seen[2] == seen[1]
    assert seen[0] in (Twist(0.1, 0, 0), Twist(0, 0, 0.5))
    commands.press("w")  # past the edge of the vx axis: ignored, said
    assert commands.note == "edge of the table"
    commands.press(" ")
    assert commands.target == zero_node(table)
    assert commands.press("q") == "quit"


def test_the_grid_check_covers_every_node_and_every_neighbour_change(tmp_path):
    table = load_steering(write_table(tmp_path / "table.json"))
    nodes, n_changes = check_grid(table, Changes(table.gait_for, table.sample_period_s))
    reachable = {k for k, row in table.rows.items() if row.reachable}
    expected = sum(
        1
        for (i, j, k) in reachable
        for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
        if (i + d[0], j + d[1], k + d[2]) in reachable
    )
    assert nodes == len(reachable) == 29 and n_changes == expected


def test_drive_refuses_a_version_1_file_before_the_port(emulator):
    result = run_cli("drive", "--port", emulator.path, str(THESIS_GAIT))
    assert result.returncode == 2 and "drive steers a steering table" in result.stderr
    assert emulator.received == []


def _leg_x_mm(frame):
    data = bytes.fromhex(frame["data"])
    return [bytemaps.LEG_SCALES[0].to_value(data[bytemaps.leg_slot(leg.vendor_id)]) for leg in LEGS]


def drive_with_keys(tmp_path, keys):
    """``drive`` into ``emulate --pty`` with stdin on a pseudo-terminal and ``keys`` typed
    ((key, seconds to wait after it), ...); (exit code, stdout, stderr, frames written, the
    terminal's local flags after the exit)."""
    table = write_table(tmp_path / "table.json")
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    master, slave = os.openpty()
    try:
        drive = subprocess.Popen(
            [sys.executable, "-m", "dogzilla_gait", "drive", "--port", path, str(table),
             "--ramp", "0.3", "--settle", "0.2", "--link-timeout", "0.2"],
            stdin=slave, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=str(REPO),
        )  # fmt: skip
        _wait_for_leg_frames(record, 10)
        for key, wait_s in keys:
            os.write(master, key.encode())
            time.sleep(wait_s)
        out, err = drive.communicate(timeout=20)
        lflag = termios.tcgetattr(slave)[3]
    finally:
        os.close(slave)
        os.close(master)
        stop_process(proc)
    frames = [json.loads(line) for line in record.read_text().splitlines()]
    writes = [f for f in frames if f["mode"] in protocol.WRITE_MODES]
    return drive.returncode, out.decode(), err.decode(), writes, lflag


@pytest.mark.realtime
def test_drive_through_a_terminal_walks_stops_and_stands(tmp_path):
    code, text, err, writes, lflag = drive_with_keys(tmp_path, (("w", 1.5), (" ", 1.0), ("q", 0)))
    assert code == 0, err
    assert lflag & termios.ICANON and lflag & termios.ECHO  # the terminal restored
    assert "reachable commands" in text and "the robot confirmed" in text
    assert "command (vx 0.1 m/s" in text  # the status line showed the walk
    legs = [f for f in writes if f["address"] == registers.LEG_POS]
    x = np.array([_leg_x_mm(f) for f in legs])
    # marking time the feet stay near x = 0; walking at 0.1 m/s they stroke +-12 mm
    assert np.ptp(x, axis=0).max() > 15
    assert [f["address"] for f in writes[-5:]] == STOP_AND_STAND


@pytest.mark.realtime
def test_ctrl_c_in_drive_stops_and_stands_at_once(tmp_path):
    code, text, err, writes, lflag = drive_with_keys(tmp_path, (("w", 1.0), ("\x03", 0)))
    assert code == 130, err
    assert "stopped by SIGINT" in err and "Traceback" not in err
    assert lflag & termios.ICANON and lflag & termios.ISIG
    assert [f["address"] for f in writes[-5:]] == STOP_AND_STAND


def _wait_for_leg_frames(record, n, timeout_s=20.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if record.exists():
            count = sum(
                f'"address": {registers.LEG_POS}' in line
                for line in record.read_text().splitlines()
            )
            if count >= n:
                return
        time.sleep(0.05)
    raise AssertionError("drive sent no gait")


def test_a_terminal_that_has_gone_reads_as_q():
    read, write = os.pipe()
    os.write(write, b"w")
    os.close(write)  # end of file after the key
    try:
        assert read_keys(read) == ["w", "q"]
    finally:
        os.close(read)
