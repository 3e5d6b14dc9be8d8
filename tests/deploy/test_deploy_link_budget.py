"""The per-tick link budget against byte counts and wire times worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait import cli
from dogzilla_gait.deploy import protocol as P
from dogzilla_gait.deploy.frames import leg_position_frames, motor_angle_frames
from dogzilla_gait.deploy.link_budget import require_fits, tick_budget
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
    assert (budget.bytes_out, budget.bytes_in) == (BLOCK_FRAME + ONE_BYTE_FRAME, ONE_BYTE_FRAME)
    # 38 bytes = 3.299 ms, plus 1 ms after each of the two commands: 5.299 ms
    tick_s = 38 * BYTE_S + 2 * 0.001
    assert budget.tick_s == pytest.approx(tick_s, rel=1e-12)
    assert budget.tick_s * 1000 == pytest.approx(5.2986, abs=1e-4)
    assert budget.load == pytest.approx(tick_s / period_s)  # 15.6 % at 34 ms, 26.5 % at 20 ms
    # the heartbeat: 18 bytes (1.5625 ms) and one gap, one read per period
    assert budget.heartbeat_s == pytest.approx(18 * BYTE_S + 0.001)
    assert budget.heartbeat_reads_per_s == pytest.approx(1 / period_s)
    assert budget.fits
    require_fits(budget)  # does not raise
    line = budget.summary()
    assert f"{budget.bytes_out} bytes out" in line and "9 bytes in" in line
    assert f"{100 * tick_s / period_s:.1f} % of the period" in line


def test_motor_angles_cost_the_same_as_feet():
    budget = tick_budget(motor_angle_frames(np.tile([0.0, 44.4, 11.5], (4, 1))), 0.02)
    assert (budget.motion_frames, budget.motion_bytes) == (1, BLOCK_FRAME)


def test_per_byte_frames_do_not_fit_20_ms_and_are_refused_with_a_fix():
    frames = leg_position_frames(STANCE, per_byte=True)
    at_34 = tick_budget(frames, 0.034)
    # 12 one-byte writes (108 B) and the read (9 B out, 9 B in): 126 bytes = 10.94 ms,
    # 13 commands 1 ms apart: 23.94 ms; fits 34 ms (70 %), not 20 ms
    assert (at_34.bytes_out, at_34.bytes_in) == (12 * ONE_BYTE_FRAME + 9, 9)
    assert at_34.tick_s == pytest.approx(126 * BYTE_S + 13 * 0.001)
    require_fits(at_34)
    at_20 = tick_budget(frames, 0.020)
    assert not at_20.fits and at_20.load == pytest.approx(at_34.tick_s / 0.020)
    with pytest.raises(SafetyError) as info:
        require_fits(at_20)
    assert "23.94 ms of the line" in info.value.cause and "20.0 ms" in info.value.cause
    assert "drop --per-byte" in info.value.fix and "23.9 ms" in info.value.fix


def test_without_heartbeat_only_the_motion_counts():
    budget = tick_budget(leg_position_frames(STANCE), 0.02, heartbeat_reads=0)
    assert (budget.bytes_out, budget.bytes_in, budget.heartbeat_reads_per_s) == (20, 0, 0.0)
    assert budget.tick_s == pytest.approx(20 * BYTE_S + 0.001)


def test_a_slower_line_is_refused_even_for_block_frames():
    budget = tick_budget(leg_position_frames(STANCE), 0.02, baudrate=9600)
    # 38 bytes at 9600 baud: 39.6 ms
    assert budget.tick_s == pytest.approx(38 * 10 / 9600 + 0.002)
    with pytest.raises(SafetyError) as info:
        require_fits(budget)
    assert "--period" in info.value.fix and "per-byte" not in info.value.fix
    assert P.BAUDRATE == 115200  # the default the other tests price


def test_dry_run_prints_the_tick_budget(gait_file, capsys):
    assert cli.main(["deploy", str(gait_file()), "--dry-run", "--duration", "0.5"]) == 0
    out = capsys.readouterr().out
    # the thesis period, by hand: 38 bytes and two 1 ms gaps = 5.30 ms of 34 ms = 15.6 %;
    # the heartbeat 18 bytes and a gap = 2.56 ms = 7.5 %; one read per 34 ms = 29.4/s
    assert "29 bytes out (1 motion frame 20 B + 1 heartbeat read 9 B), 9 bytes in" in out
    assert "5.30 ms on the wire" in out and "15.6 % of the period" in out
    assert "heartbeat 7.5 %, 29.4 reads/s" in out


def test_a_tick_longer_than_its_period_is_refused_before_any_frame(gait_file, capsys):
    path = gait_file(period_s=8.0)  # slow enough for the servos at 20 ms
    args = ["deploy", str(path), "--dry-run", "--duration", "0.5", "--period", "0.02"]
    assert cli.main(args) == 0
    capsys.readouterr()
    assert cli.main(args + ["--per-byte"]) == 2
    out, err = capsys.readouterr()
    assert "one tick needs 23.94 ms of the line" in err and "drop --per-byte" in err
    assert " s  55 00" not in out and "Traceback" not in err
