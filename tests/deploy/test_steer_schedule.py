"""Steered deploys before the port opens: the schedule, the cycles and their changes, and
the bad input refused with no byte sent."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import THESIS_GAIT
from test_deploy_cli import run_cli

from dogzilla_gait.deploy.replay.plan import PHASE_GAIT, PHASE_RAMP_IN, PHASE_RAMP_OUT
from dogzilla_gait.deploy.steering import cycles as cycles_module
from dogzilla_gait.deploy.steering.cycles import Changes
from dogzilla_gait.deploy.steering.plan import ScheduleCycles, precheck, schedule_cycles
from dogzilla_gait.deploy.steering.schedule import GaitSource, Segment, command_at, load_path
from dogzilla_gait.deploy.steering.stream import SteeredStream
from dogzilla_gait.errors import ParameterError, SafetyError
from dogzilla_gait.policies.command_table import (
    ROW_FIELDS,
    CommandTable,
    TableRow,
    load_steering,
    save_command_table,
)
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import load_gait_file
from dogzilla_gait.policies.servo_speed import joint_step_excess
from dogzilla_gait.policies.steer import Twist, leg_strokes

# A hand-made trot table (the searched one comes later): one gait everywhere, gains 1.
ROW = dict(x_centre_mm=0.0, y_centre_mm=0.0, zn_mm=105.0, zm_mm=15.0, beta=0.6,
           period_s=0.4, gain_vx=1.0, gain_vy=1.0, gain_wz=1.0)  # fmt: skip
AXES = ((-0.1, 0.0, 0.1), (-0.05, 0.0, 0.05), (-1.0, -0.5, 0.0, 0.5, 1.0))
SAMPLE_S = 0.02
PERIOD_S = 0.4
SAMPLES_PER_CYCLE = 20  # 0.4 s / 0.02 s


def write_table(path, axes=AXES):
    """Save the hand-made table; a node whose strokes leave LEG_LIMIT or whose joints turn
    faster than the servos at 20 ms is marked unreachable, as the search marks it."""
    params = GaitParams(xs_mm=0.0, xg_mm=0.0, beta=0.6, period_s=PERIOD_S, phase_order="trot")
    rows = {}
    for i, vx in enumerate(axes[0]):
        for j, vy in enumerate(axes[1]):
            for k, wz in enumerate(axes[2]):
                twist = Twist(vx, vy, wz)
                try:
                    strokes = leg_strokes(params, twist)
                    reason = (
                        ""
                        if joint_step_excess(params, SAMPLE_S, strokes=strokes) == 0
                        else "servo speed"
                    )
                except ParameterError as exc:
                    reason = exc.cause
                values = None if reason else tuple(ROW[f] for f in ROW_FIELDS)
                rows[(i, j, k)] = TableRow(twist, values, reason)
    table = CommandTable(axes=axes, rows=rows, phase_order="trot", sample_period_s=SAMPLE_S)
    save_command_table(path, table)
    return path


@pytest.fixture
def table_file(tmp_path):
    return write_table(tmp_path / "table.json")


@pytest.fixture
def changes(table_file):
    return Changes(load_steering(table_file).gait_for, SAMPLE_S)


def test_a_path_file_is_read_with_missing_speeds_zero(tmp_path):
    path = tmp_path / "path.json"
    path.write_text(
        json.dumps([{"vx": 0.1, "duration_s": 2}, {"yaw_rate": 0.5, "duration_s": 1.5}])
    )
    segments = load_path(path)
    assert segments == [Segment(Twist(0.1, 0, 0), 2.0), Segment(Twist(0, 0, 0.5), 1.5)]
    assert command_at(segments, 1.99) == Twist(0.1, 0, 0)
    assert command_at(segments, 2.0) == Twist(0, 0, 0.5)
    assert command_at(segments, 3.5) is None


@pytest.mark.parametrize(
    "text, words",
    [
        ('[{"vx": NaN, "duration_s": 1}]', "not finite"),
        ('[{"vx": 0.1, "duration_s": -1}]', "not a positive time"),
        ('[{"vx": 0.1, "duration_s": 0}]', "not a positive time"),
        ('[{"vx": 0.1, "speed": 2, "duration_s": 1}]', "unknown key 'speed'"),
        ('[{"vx": 0.1}]', "missing 'duration_s'"),
        ('[{"vx": "fast", "duration_s": 1}]', "must be a number"),
        ("[]", "non-empty JSON list"),
        ('{"vx": 0.1}', "non-empty JSON list"),
    ],
)
def test_bad_paths_are_refused_naming_the_segment(tmp_path, text, words):
    path = tmp_path / "path.json"
    path.write_text(text)
    with pytest.raises(ParameterError, match=words):
        load_path(path)


def test_a_version_1_file_walks_forward_only():
    source = GaitSource(load_gait_file(THESIS_GAIT), "thesis.json")
    params, strokes = source.gait_for(Twist(0.02, 0.0, 0.0))
    assert strokes is None and params == load_gait_file(THESIS_GAIT).params
    with pytest.raises(ParameterError, match="a turn asked of a version-1 file"):
        source.gait_for(Twist(0.0, 0.0, 0.3))
    with pytest.raises(ParameterError, match="a turn asked of a version-1 file"):
        source.gait_for(Twist(0.0, 0.05, 0.0))
    with pytest.raises(ParameterError, match="backwards"):
        source.gait_for(Twist(-0.05, 0.0, 0.0))


def test_the_gait_changes_only_at_cycle_boundaries(changes):
    # two cycles backward, then two forward; ramps of 10 samples (0.2 s)
    segments = [Segment(Twist(-0.1, 0, 0), 2 * PERIOD_S), Segment(Twist(0.1, 0, 0), 2 * PERIOD_S)]
    cycles = schedule_cycles(segments, changes)
    # forward is one blend (the midpoint, vx 0) away: 2 + 1 + 2 cycles. Half the blend is
    # each segment's, so each moves 2 T vx + T vx / 2 = 0.2 T: vx = 0.08 m/s
    assert [c.twist.vx_mps for c in cycles] == pytest.approx([-0.08, -0.08, 0.0, 0.08, 0.08])
    player = ScheduleCycles(cycles, changes, (-1.0, 1.0))
    stream = SteeredStream(player.first(), player, SAMPLE_S, 10, (0.0, 0.0, 105.0))
    rates, phases = [], []
    while True:
        rate = stream.gait.twist.vx_mps
        sample = stream.next_sample()
        if sample is None:
            break
        rates.append(rate)
        phases.append(sample[1])
    rates, phases = np.array(rates), np.array(phases)
    # ramp in 10, five cycles of 20 samples, ramp out 10
    assert len(rates) == 10 + 5 * SAMPLES_PER_CYCLE + 10
    assert np.all(phases[:10] == PHASE_RAMP_IN) and np.all(phases[-10:] == PHASE_RAMP_OUT)
    assert np.all(phases[10:-10] == PHASE_GAIT)
    changed = np.flatnonzero(np.diff(rates)) + 1
    # the gait phase starts at sample 10 on a boundary: changes at 10 + 40 (the blend), + 60
    assert changed.tolist() == [10 + 2 * SAMPLES_PER_CYCLE, 10 + 3 * SAMPLES_PER_CYCLE]
    assert rates[10 + 2 * SAMPLES_PER_CYCLE] == 0.0


def test_a_steep_change_gets_blend_cycles_evenly_between(changes):
    # backward to forward flips every stroke: FL, lifting at the boundary, would be placed
    # 24 mm further forward within one 20 ms sample
    direct = cycles_module.change_problems(
        changes.gait(Twist(-0.1, 0, 0)), changes.gait(Twist(0.1, 0, 0)), SAMPLE_S
    )
    assert direct and "FL foot moves 24.3 mm" in direct[0]
    chain = changes.chain(Twist(-0.1, 0, 0), Twist(0.1, 0, 0))
    assert [g.twist for g in chain] == [Twist(0.0, 0, 0), Twist(0.1, 0, 0)]


def test_a_change_no_blend_can_make_is_refused(changes, monkeypatch):
    monkeypatch.setattr(cycles_module, "MAX_BLENDS", 0)
    with pytest.raises(SafetyError, match="even with 0 blend cycles"):
        changes.chain(Twist(-0.1, 0, 0), Twist(0.1, 0, 0))


def test_the_precheck_covers_every_heading_correction(changes):
    from dogzilla_gait.deploy.steering.heading import HeadingGains, HeadingHold

    cycles = schedule_cycles([Segment(Twist(0.1, 0, 0), 1.0)], changes)
    gains = HeadingGains(max_radps=0.3, step_radps=0.1, slew_steps=1)
    player = ScheduleCycles(cycles, changes, (-1.0, 1.0), HeadingHold(gains))
    # corrections -0.3..0.3 in 0.1 steps (7): from each, the nearest correction it can move
    # to (itself first) is a safe change here, so one check each
    assert precheck(player) == 7
    assert player.candidates(Twist(0.1, 0, 0), 0.3) == pytest.approx([0.2, 0.3])
    assert player.candidates(Twist(0.1, 0, 0), 0.0) == pytest.approx([-0.1, 0.0, 0.1])
    assert precheck(ScheduleCycles(cycles, changes, (-1.0, 1.0), None)) == 1


# --- through the command line: refused before the port opens, nothing received -------
def _refused(emulator, *args):
    result = run_cli("deploy", *args, "--port", emulator.path)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines[0].startswith("dogzilla-gait: error:") and "Traceback" not in result.stderr
    assert len(lines) == 2 and lines[1].startswith("  fix:")
    assert emulator.received == []  # not a byte: refused before the port was opened
    return lines[0]


def test_a_turn_asked_of_a_version_1_file_sends_nothing(emulator):
    line = _refused(emulator, str(THESIS_GAIT), "--yaw-rate", "0.5", "--duration", "1")
    assert "a turn asked of a version-1 file" in line


@pytest.mark.parametrize(
    "flags, words",
    [
        (("--yaw-rate", "1.5", "--duration", "1"), "wz_radps = 1.5 is outside the table's range"),
        (("--vx", "0.1", "--yaw-rate", "0.8", "--duration", "1"), "marked unreachable"),
        (("--vx", "0.05", "--duration", "-1"), "not a positive time"),
        (("--vx", "nan", "--duration", "1"), "not finite"),
    ],
)
def test_bad_commands_of_a_table_send_nothing(emulator, table_file, flags, words):
    assert words in _refused(emulator, str(table_file), *flags)


@pytest.mark.parametrize(
    "segments, words",
    [
        ([{"vx": 0.05, "duration_s": 1}, {"vx": math.nan, "duration_s": 1}], "segment 1: vx = nan"),
        ([{"vx": 0.05, "duration_s": -2}], "segment 0: duration -2 s"),
        (
            [{"vx": 0.05, "duration_s": 1}, {"yaw_rate": 3, "duration_s": 1}],
            "segment 1: wz_radps = 3",
        ),
        ([{"vx": 0.05, "duration_s": 1, "heading": 90}], "unknown key 'heading'"),
    ],
)
def test_bad_paths_send_nothing(emulator, table_file, tmp_path, segments, words):
    path = tmp_path / "path.json"
    path.write_text(json.dumps(segments))  # json writes nan as NaN, which Python reads back
    assert words in _refused(emulator, str(table_file), "--path", str(path))


def test_a_dry_run_of_a_path_prints_its_cycles(table_file, tmp_path):
    path = tmp_path / "path.json"
    path.write_text(json.dumps([{"vx": -0.1, "duration_s": 0.8}, {"vx": 0.1, "duration_s": 0.4}]))
    result = run_cli("deploy", str(table_file), "--path", str(path), "--dry-run", "--ramp", "0.2")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "segment 0: (vx -0.1 m/s, vy 0 m/s, wz 0 rad/s) for 0.8 s: 2 cycles of 0.4 s" in out
    assert "1 blend cycles between segments" in out
    assert "one cycle of the zero command before and after: the ramps mark time" in out
    # ramps of 10 samples; a cycle of 20 at rest, 2 back, 1 blend, 1 forward, 1 at rest
    assert f"{10 + 6 * SAMPLES_PER_CYCLE + 10} samples every 20.0 ms" in out
    assert "port not opened" in out


def test_a_forward_path_of_a_version_1_file_plays_without_heading_hold(tmp_path):
    path = tmp_path / "path.json"
    path.write_text(json.dumps([{"vx": 0.02, "duration_s": 4}, {"vx": 0.0, "duration_s": 4}]))
    result = run_cli("deploy", str(THESIS_GAIT), "--path", str(path), "--dry-run")
    assert result.returncode == 0, result.stderr
    assert "heading hold off: a version-1 file walks straight only" in result.stdout
    # the thesis gait's period is 4 s: one cycle per segment
    assert "segment 1: (vx 0 m/s, vy 0 m/s, wz 0 rad/s) for 4 s: 1 cycles of 4 s" in result.stdout


def test_a_segment_is_scaled_to_whole_cycles_that_turn_and_travel_what_it_asks(changes):
    from dogzilla_gait.deploy.steering.plan import exact_command

    # 0.8 rad/s for 3 s = 2.4 rad: 7.5 cycles of 0.4 s round to 8, at 2.4 / 3.2 = 0.75 rad/s
    twist, n = exact_command(Segment(Twist(0, 0, 0.8), 3.0), changes)
    assert n == 8 and twist.wz_radps == pytest.approx(0.75)
    # 0.1 m/s for 2.1 s = 0.21 m: 5 cycles would need 0.105 m/s, outside the box (0.1),
    # so 6 cycles at 0.21 / 2.4 = 0.0875 m/s
    twist, n = exact_command(Segment(Twist(0.1, 0, 0), 2.1), changes)
    assert n == 6 and twist.vx_mps == pytest.approx(0.0875)


def test_a_path_with_a_command_or_a_table_with_a_policy_sends_nothing(
    emulator, table_file, tmp_path
):
    path = tmp_path / "path.json"
    path.write_text(json.dumps([{"vx": 0.05, "duration_s": 1}]))
    line = _refused(emulator, str(table_file), "--path", str(path), "--vx", "0.1")
    assert "--vx/--speed cannot go with it" in line
    line = _refused(emulator, str(table_file), "--vx", "0.1", "--policy", str(tmp_path / "p.npz"))
    assert "it does not steer" in line


def test_vx_is_the_forward_speed_of_a_version_1_file_as_speed_was():
    result = run_cli("deploy", str(THESIS_GAIT), "--vx", "0.02", "--dry-run", "--duration", "0.2")
    assert result.returncode == 0, result.stderr
    assert "has no per-speed table; --speed 0.02 ignored" in result.stderr
    assert "segment" not in result.stdout  # the replay of before, not a schedule
