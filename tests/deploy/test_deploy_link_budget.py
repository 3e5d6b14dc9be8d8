"""The per-tick link budget against byte counts and wire times worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait import cli
from dogzilla_gait.deploy.wire import protocol
from dogzilla_gait.deploy.wire.frames import leg_position_frames, motor_angle_frames
from dogzilla_gait.deploy.wire.link_budget import require_fits, tick_budget
from dogzilla_gait.errors import SafetyError

STANCE = np.tile([0.0, 0.0, 105.0], (4, 1))
# By hand from the vendor frame layout 55 00 LEN MODE ADDR DATA CHK 00 AA (8 bytes around
# the data): a 12-byte LEG_POS block is 20 bytes; a one-byte write, a one-byte read
# request (DATA = N) and a one-byte reply are 9 bytes each.
BLOCK_FRAME, ONE_BYTE_FRAME = 20, 9
BIT_S = 1 / 115200  # 115200 baud
BYTE_S = 10 * BIT_S  # 8N1: start + 8 data + stop


@pytest.mark.parametrize("period_s", [0.034, 0.020])
def test_block_tick_at_the_thesis_and_a_fast_period(period_s):
    budget = tick_budget(leg_position_frames(STANCE), period_s)
    # the block and two heartbeat reads (one after the sample, one at the half period)
    out, back = BLOCK_FRAME + 2 * ONE_BYTE_FRAME, 2 * ONE_BYTE_FRAME
    assert (budget.bytes_out, budget.bytes_in) == (out, back)
    # 56 bytes = 4.861 ms, plus 1 ms after each of the three commands: 7.861 ms
    tick_s = 56 * BYTE_S + 3 * 0.001
    assert budget.tick_s == pytest.approx(tick_s, rel=1e-12)
    assert budget.tick_s * 1000 == pytest.approx(7.8611, abs=1e-4)
    assert budget.load == pytest.approx(tick_s / period_s)  # 23.1 % at 34 ms, 39.3 % at 20 ms
    # the heartbeat: twice 18 bytes (1.5625 ms) and a gap, two reads per period
    assert budget.heartbeat_s == pytest.approx(2 * (18 * BYTE_S + 0.001))
    assert budget.heartbeat_reads_per_s == pytest.approx(2 / period_s)
    assert budget.fits
    require_fits(budget)  # does not raise
    line = budget.summary()
    assert f"{budget.bytes_out} bytes out" in line and "18 bytes in" in line
    assert f"{100 * tick_s / period_s:.1f} % of the period" in line


def test_motor_angles_cost_the_same_as_feet():
    budget = tick_budget(motor_angle_frames(np.tile([0.0, 44.4, 11.5], (4, 1))), 0.02)
    assert (budget.motion_frames, budget.motion_bytes) == (1, BLOCK_FRAME)


def test_per_byte_frames_do_not_fit_20_ms_and_are_refused_with_a_fix():
    frames = leg_position_frames(STANCE, per_byte=True)
    at_34 = tick_budget(frames, 0.034)
    # 12 one-byte writes (108 B) and two reads (18 B out, 18 B in): 144 bytes = 12.5 ms,
    # 14 commands 1 ms apart: 26.5 ms; fits 34 ms (78 %), not 20 ms
    assert (at_34.bytes_out, at_34.bytes_in) == (12 * ONE_BYTE_FRAME + 18, 18)
    assert at_34.tick_s == pytest.approx(144 * BYTE_S + 14 * 0.001)
    require_fits(at_34)
    at_20 = tick_budget(frames, 0.020)
    assert not at_20.fits and at_20.load == pytest.approx(at_34.tick_s / 0.020)
    with pytest.raises(SafetyError) as info:
        require_fits(at_20)
    assert "26.50 ms of the line" in info.value.cause and "20.0 ms" in info.value.cause
    assert "drop --per-byte" in info.value.fix and "26.5 ms" in info.value.fix


def test_without_heartbeat_only_the_motion_counts():
    budget = tick_budget(leg_position_frames(STANCE), 0.02, heartbeat_reads=0)
    assert (budget.bytes_out, budget.bytes_in, budget.heartbeat_reads_per_s) == (20, 0, 0.0)
    assert budget.tick_s == pytest.approx(20 * BYTE_S + 0.001)


def test_a_slower_line_is_refused_even_for_block_frames():
    budget = tick_budget(leg_position_frames(STANCE), 0.02, baudrate=9600)
    # 56 bytes at 9600 baud: 58.3 ms
    assert budget.tick_s == pytest.approx(56 * 10 / 9600 + 0.003)
    with pytest.raises(SafetyError) as info:
        require_fits(budget)
    assert "--period" in info.value.fix and "per-byte" not in info.value.fix
    assert protocol.BAUDRATE == 115200  # the default the other tests price


def test_dry_run_prints_the_tick_budget(gait_file, capsys):
    assert cli.main(["deploy", str(gait_file()), "--dry-run", "--duration", "0.5"]) == 0
    out = capsys.readouterr().out
    # the thesis period, by hand: 56 bytes and three 1 ms gaps = 7.86 ms of 34 ms = 23.1 %;
    # the heartbeat twice 18 bytes and a gap = 5.125 ms = 15.1 %; two reads per 34 ms = 58.8/s
    assert "38 bytes out (1 motion frame 20 B + 2 heartbeat reads 18 B), 18 bytes in" in out
    assert "7.86 ms on the wire" in out and "23.1 % of the period" in out
    assert "heartbeat 15.1 %, 58.8 reads/s" in out
    # 0.9 x 34 ms - 5 ms = 25.6 ms is below the 100 ms floor
    assert "link loss: stop when the robot is silent for 100 ms" in out


def test_dry_run_prints_the_silence_budget_of_a_long_period_and_a_given_one(gait_file, capsys):
    path = str(gait_file())
    assert cli.main(["deploy", path, "--dry-run", "--duration", "1", "--period", "0.2"]) == 0
    assert "silent for 175 ms" in capsys.readouterr().out  # 0.9 x 200 ms - 5 ms
    args = ["deploy", path, "--dry-run", "--duration", "0.5", "--link-timeout", "0.3"]
    assert cli.main(args) == 0
    assert "silent for 300 ms (--link-timeout)" in capsys.readouterr().out


def test_a_tick_longer_than_its_period_is_refused_before_any_frame(gait_file, capsys):
    path = gait_file(period_s=8.0)  # slow enough for the servos at 20 ms
    args = ["deploy", str(path), "--dry-run", "--duration", "0.5", "--period", "0.02"]
    assert cli.main(args) == 0
    capsys.readouterr()
    assert cli.main(args + ["--per-byte"]) == 2
    out, err = capsys.readouterr()
    assert "one tick needs 26.50 ms of the line" in err and "drop --per-byte" in err
    assert " s  55 00" not in out and "Traceback" not in err
