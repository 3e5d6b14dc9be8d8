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

from dogzilla_gait.deploy.steering.corrections import HeadingCorrections
from dogzilla_gait.deploy.steering.cycles import Changes
from dogzilla_gait.deploy.steering.drive import DriveCommands, check_grid, neighbours, zero_node
from dogzilla_gait.deploy.steering.heading import HeadingHold
from dogzilla_gait.deploy.steering.keys import parse_keys, read_keys
from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.policies.command_table import load_steering
from dogzilla_gait.policies.kinematics import LEGS
from dogzilla_gait.policies.steer import Twist

UNEVEN_FEET = "0.5,1.0,0.5,1.0"  # FL, FR, RL, RR: the left feet slip, the dog turns
WALK_TRIES = 3
SEARCHED_TABLE = "configs/gaits/steer.json"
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
    grid = check_grid(table, Changes(table.gait_for, table.sample_period_s))
    reachable = {k for k, row in table.rows.items() if row.reachable}
    expected = sum(
        1
        for (i, j, k) in reachable
        for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
        if (i + d[0], j + d[1], k + d[2]) in reachable
    )
    assert grid.nodes == len(reachable) == 29 and grid.changes == expected
    assert grid.checked == 0 and set(grid.blends) == {
        (n, m) for n in reachable for m in neighbours(table, n)
    }


def test_drive_corrects_the_next_cycle_toward_the_integrated_commanded_heading(tmp_path):
    table = load_steering(write_table(tmp_path / "table.json"))
    changes = Changes(table.gait_for, table.sample_period_s)
    heading = HeadingCorrections(changes, table.box()[2], HeadingHold())
    commands = DriveCommands(table, changes, heading)
    gait = commands.first()
    heading.observe(0.0)  # the heading held
    heading.observe(10.0)  # the dog was pulled 10 deg left
    gait = commands(gait)
    # kp 1/s on 10 deg asks about -0.17 rad/s; the slew limit allows two 0.05 steps a cycle
    assert gait.twist == Twist(0, 0, -0.1) and heading.errors_deg == [-10.0]
    heading.observe(0.0)  # back on the heading: the correction comes back toward 0
    gait = commands(gait)
    assert abs(gait.twist.wz_radps) < 0.1
    commands.press("a")  # turn left at 0.5 rad/s: the reference turns with the command
    yaw, reference = 0.0, []
    for _ in range(4):
        nominal = commands.heading.nominal.wz_radps
        yaw += np.degrees(nominal * gait.period_s)
        heading.observe(yaw)  # the dog turns exactly as commanded
        gait = commands(gait)
        reference.append(heading.hold.reference_deg)
    assert commands.twist(commands.node) == Twist(0, 0, 0.5)
    assert reference[-1] == pytest.approx(yaw, abs=1e-9)  # integrated command, no error
    assert heading.corrections[-1] == 0.0


def test_the_grid_check_with_heading_hold_covers_every_correction(tmp_path):
    table = load_steering(write_table(tmp_path / "table.json"))
    changes = Changes(table.gait_for, table.sample_period_s)
    free = check_grid(table, changes)
    held = check_grid(table, changes, HeadingCorrections(changes, table.box()[2], HeadingHold()))
    assert held.nodes == free.nodes and held.changes == free.changes
    # every node and change with each of up to 13 corrections, each tried at least once
    assert held.checked >= 13 * free.nodes
    # a correction can make a change steeper: it then takes more blends, never fewer
    assert all(held.blends[k] >= free.blends[k] for k in free.blends)
    assert sum(held.blends.values()) > sum(free.blends.values())


def test_drive_refuses_a_version_1_file_before_the_port(emulator):
    result = run_cli("drive", "--port", emulator.path, str(THESIS_GAIT))
    assert result.returncode == 2 and "drive steers a steering table" in result.stderr
    assert emulator.received == []


def _leg_x_mm(frame):
    data = bytes.fromhex(frame["data"])
    return [bytemaps.LEG_SCALES[0].to_value(data[bytemaps.leg_slot(leg.vendor_id)]) for leg in LEGS]


def drive_with_keys(
    tmp_path, keys, emulator_args=(), drive_args=(), table=None, what=None, env=None
):
    """``drive`` of ``what`` (arguments; default ``table``, default the hand-made one) into
    ``emulate --pty EMULATOR_ARGS`` with stdin on a pseudo-terminal and ``keys`` typed ((key,
    seconds to wait after it), ...; a callable key is called with the drive's process),
    drive's environment ``env`` (None: this one's); (exit code, stdout, stderr, frames
    written, the terminal's local flags after the exit)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    if what is None:
        what = [str(write_table(tmp_path / "table.json") if table is None else table)]
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record), *emulator_args)
    master, slave = os.openpty()
    try:
        drive = subprocess.Popen(
            [sys.executable, "-m", "dogzilla_gait", "drive", "--port", path, *what,
             "--ramp", "0.3", "--settle", "0.2", "--link-timeout", "0.2", *drive_args],
            stdin=slave, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=str(REPO),
            env=env,
        )  # fmt: skip
        _wait_for_leg_frames(record, 10)
        for key, wait_s in keys:
            if callable(key):  # something else done to the drive (a signal, the link)
                key(drive)
            else:
                os.write(master, key.encode())
            time.sleep(wait_s)
        out, err = drive.communicate(timeout=30)
        lflag = termios.tcgetattr(slave)[3]
    finally:
        os.close(slave)
        os.close(master)
        code, _, emulator_err = stop_process(proc)
    assert code == 0, emulator_err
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


def sim_drive(tmp_path, keys, drive_args=(), table=None):
    """``drive`` with ``keys`` typed into the MuJoCo body on feet of unequal friction
    (``emulate --pty --sim --foot-friction``); (drive's stdout, the sim log), driven again
    while the emulator skipped simulated time (a busy machine: not judged)."""
    pytest.importorskip("mujoco")
    for attempt in range(WALK_TRIES):
        folder = tmp_path / f"try-{attempt}"
        log = folder / "sim.json"
        code, text, err, _, _ = drive_with_keys(
            folder, keys, ("--sim", "--sim-log", str(log), "--foot-friction", UNEVEN_FEET),
            drive_args, table,
        )  # fmt: skip
        assert code == 0, err
        summary = json.loads(log.read_text())
        if summary["skipped_commanded_s"] == 0:
            return text, summary
    pytest.fail(f"the emulator skipped simulated time in {WALK_TRIES} drives: not judged")


def yaw_drift_deg(summary):
    """The base's yaw change over the run, unwrapped through the path rows, deg."""
    yaw = np.unwrap(np.radians([row[3] for row in summary["path"]]))
    return float(np.degrees(yaw[-1] - yaw[0]))


def held_and_free(tmp_path, keys, table=None):
    """The yaw drift of one drive with heading hold and one without, deg."""
    drift = {}
    for flag in ((), ("--no-heading-hold",)):
        text, summary = sim_drive(tmp_path / ("free" if flag else "held"), keys, flag, table)
        assert ("heading hold off" if flag else "heading hold on:") in text
        assert summary["falls"] == 0
        # the path's last row and final_yaw_deg agree (modulo a turn)
        assert abs((yaw_drift_deg(summary) - summary["final_yaw_deg"] + 180) % 360 - 180) < 1.0
        drift[bool(flag)] = abs(yaw_drift_deg(summary))
    return drift[False], drift[True]


@pytest.mark.realtime
def test_drive_holds_its_heading_on_uneven_feet(tmp_path):
    """6 s forward at 0.1 m/s on feet that pull the dog left: heading hold keeps it within
    a few degrees (3.6 to 5.5 deg measured); without it the dog turns away (77 deg)."""
    held, free = held_and_free(tmp_path, (("w", 6.0), ("q", 0)))
    print(f"drive 6 s at 0.1 m/s, uneven feet: yaw drift held {held:.1f} deg, free {free:.1f}")
    assert held < 8.0
    assert free > max(30.0, 4 * held)


@pytest.mark.slow
@pytest.mark.realtime
def test_drive_holds_2_m_straight_within_5_degrees_with_the_searched_table(tmp_path):
    """2 m at 0.2 m/s (two ``w``) on uneven feet, with the table the search made."""
    table = os.environ.get("DOGZILLA_STEER_TABLE", SEARCHED_TABLE)
    held, free = held_and_free(tmp_path, (("w", 0.4), ("w", 10.0), ("q", 0)), table)
    print(f"drive 2 m at 0.2 m/s, uneven feet: yaw drift held {held:.1f} deg, free {free:.1f}")
    assert held <= 5.0 < free
