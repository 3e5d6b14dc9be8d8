"""A steered deploy with heading hold on the wire: its heartbeat, and its ways out (into the
kinematic emulator: the wire, not the walk, is tested)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
from conftest import REPO
from test_deploy_cli import run_cli, start_emulator, stop_process
from test_steer_schedule import write_table

from dogzilla_gait.deploy.steering.loop import steered_tick_budget
from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.frames import leg_position_frames

STOP_AND_STAND = [registers.VX, registers.VY, registers.MARK_TIME, registers.VYAW, registers.STAND]


def recorded(record):
    return [json.loads(line) for line in record.read_text().splitlines()]


def test_the_steered_tick_fits_its_period_with_the_yaw_reads():
    budget = steered_tick_budget(leg_position_frames([[0.0, 0.0, 105.0]] * 4), 0.020)
    # LEG_POS 20 B; a read request 9 B and its 4-byte float reply 12 B, twice:
    # (20 + 18 + 24) B * 10 bit / 115200 + 3 gaps of 1 ms = 8.382 ms
    assert (budget.bytes_out, budget.bytes_in) == (38, 24)
    assert budget.tick_s == pytest.approx(62 * 10 / 115200 + 0.003)
    assert budget.fits and budget.load == pytest.approx(0.419, abs=0.001)


@pytest.mark.realtime
def test_heading_hold_reads_the_yaw_twice_a_tick_and_ends_with_stop_and_stand(tmp_path):
    table = write_table(tmp_path / "table.json")
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    try:
        result = run_cli(
            "deploy", str(table), "--yaw-rate", "0.5", "--cycles", "2", "--port", path,
            "--ramp", "0.2", "--settle", "0.2", "--link-timeout", "0.2",
        )  # fmt: skip
    finally:
        stop_process(proc)
    assert result.returncode == 0, result.stderr
    assert "heading hold on" in result.stdout and "heading hold over" in result.stdout
    frames = recorded(record)
    legs = [k for k, f in enumerate(frames) if f["address"] == registers.LEG_POS]
    # two 0.4 s cycles at 20 ms, one at rest before and after, 0.2 s ramps
    assert len(legs) == 4 * 20 + 2 * 10
    during = frames[legs[0] : legs[-1]]
    yaw_reads = [f for f in during if f["address"] == registers.IMU_YAW]
    battery = [f for f in during if f["address"] == registers.BATTERY and f["mode"] == 2]
    # two a tick; a read with no room before the next half period (this process late by a
    # few ms) is left out by design (beat_by), so a stall may cost one or two of 198
    assert 2 * (len(legs) - 1) - 2 <= len(yaw_reads) <= 2 * (len(legs) - 1) and not battery
    writes = [f for f in frames if f["mode"] in protocol.WRITE_MODES]
    assert [f["address"] for f in writes[-5:]] == STOP_AND_STAND


@pytest.mark.realtime
def test_ctrl_c_during_heading_hold_stops_and_stands(tmp_path):
    table = write_table(tmp_path / "table.json")
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--record", str(record))
    try:
        deploy = subprocess.Popen(
            [sys.executable, "-m", "dogzilla_gait", "deploy", str(table), "--yaw-rate", "0.5",
             "--duration", "20", "--port", path, "--settle", "0.2", "--link-timeout", "0.2"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO),
        )  # fmt: skip
        end = time.monotonic() + 20
        while time.monotonic() < end:
            if record.exists() and record.read_text().count(f'"address": {registers.LEG_POS}') > 60:
                break
            time.sleep(0.05)
        deploy.send_signal(signal.SIGINT)
        _, err = deploy.communicate(timeout=20)
    finally:
        stop_process(proc)
    assert deploy.returncode == 130, err
    assert "stopped by SIGINT" in err and "Traceback" not in err
    writes = [f for f in recorded(record) if f["mode"] in protocol.WRITE_MODES]
    assert [f["address"] for f in writes[-5:]] == STOP_AND_STAND


@pytest.mark.realtime
def test_a_silent_robot_stops_a_heading_hold_run(tmp_path):
    table = write_table(tmp_path / "table.json")
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--silent-after", "2.5", "--record", str(record))
    try:
        result = run_cli(
            "deploy", str(table), "--yaw-rate", "0.5", "--duration", "10", "--port", path,
            "--settle", "0.2",
        )  # fmt: skip
    finally:
        stop_process(proc)
    assert result.returncode == 2
    assert "stopped early: no reply from the robot" in result.stderr
    writes = [f for f in recorded(record) if f["mode"] in protocol.WRITE_MODES]
    assert [f["address"] for f in writes[-5:]] == STOP_AND_STAND and writes[-1]["silent"]


def test_a_log_with_heading_hold_is_refused_before_the_port(emulator, tmp_path):
    table = write_table(tmp_path / "table.json")
    result = run_cli(
        "deploy", str(table), "--yaw-rate", "0.5", "--port", emulator.path,
        "--log", str(tmp_path / "run.jsonl"),
    )  # fmt: skip
    assert result.returncode == 2 and "add --no-heading-hold to log the run" in result.stderr
    assert emulator.received == [] and not (tmp_path / "run.jsonl").exists()


def test_without_heading_hold_a_steered_run_is_a_replay_plan(tmp_path):
    table = write_table(tmp_path / "table.json")
    result = run_cli(
        "deploy", str(table), "--yaw-rate", "0.5", "--cycles", "2", "--no-heading-hold",
        "--dry-run", "--ramp", "0.2",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    # rest -> turn, turn -> turn, turn -> rest
    assert "heading hold off; 3 changes checked" in result.stdout
    assert "100 samples every 20.0 ms" in result.stdout  # 2 + 2 cycles of 20, ramps of 10
    # the replay's own budget line: battery heartbeat, 7.86 ms of 20 ms
    assert "7.86 ms on the wire" in result.stdout and "IMU yaw" not in result.stdout
