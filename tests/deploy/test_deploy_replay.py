"""Replay end to end against the emulator: trajectory, period, faults, refusals.

The pure planning (ramps, limits, the stance read back) is in test_deploy_plan.py.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from dogzilla_gait import cli
from dogzilla_gait.deploy.replay.loop import default_link_timeout, jitter_stats_ms, run_replay
from dogzilla_gait.deploy.replay.plan import ReplayPlan, measured_stance, plan_replay, require_safe
from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.emulator.virtual_robot import KinematicBody, VirtualDogzilla
from dogzilla_gait.errors import SafetyError
from dogzilla_gait.policies.gait import GaitParams

PERIOD = 0.034
# Tests that are not about a silent robot tolerate a loaded machine's late replies beyond
# the default budget's 0.1 s floor.
WALK_LINK_TIMEOUT_S = 0.2
STOP_AND_STAND = [registers.VX, registers.VY, registers.MARK_TIME, registers.VYAW, registers.STAND]
# Resolution of the LEG_POS bytes (mm): x and y decode to bin centres, z likewise.
HALF_STEP = np.array([35 / 128, 18 / 128, 40 / 255]) / 2


def decode_by_hand(data: bytes) -> np.ndarray:
    """Independent decoding of 12 LEG_POS bytes into LEGS order (FL, FR, RL, RR)."""
    b = np.frombuffer(data, dtype=np.uint8).reshape(4, 3).astype(float)  # vendor legs 1-4
    feet = np.empty((4, 3))
    feet[:, 0] = (b[:, 0] - 127.5) * 35 / 128
    feet[:, 1] = (b[:, 1] - 127.5) * 18 / 128
    feet[:, 2] = np.where(b[:, 2] == 255, 115.0, 75 + (b[:, 2] + 0.5) * 40 / 255)
    return feet[[0, 1, 3, 2]]  # vendor 1 LF, 2 RF, 4 LR, 3 RR


def small_plan(**kwargs) -> ReplayPlan:
    params = GaitParams(xs_mm=-25.0, xg_mm=25.0, zm_mm=12.0, period_s=1.0)
    options = dict(duration_s=1.5, ramp_s=0.2)
    options.update(kwargs)
    return plan_replay(params, PERIOD, **options)


def test_out_of_limit_plan_is_refused_and_sends_zero_bytes(emulator):
    plan = small_plan()
    feet = plan.feet_mm.copy()
    feet[7, 2, 2] = 120.0  # RL z beyond 115
    feet[9, 0, 0] = -36.0
    bad = ReplayPlan(plan.params, PERIOD, feet, plan.phase)
    with pytest.raises(SafetyError) as info:
        require_safe(bad)
    assert "sample 7 RL z = 120.00 mm" in info.value.cause
    assert "sample 9 FL x = -36.00 mm" in info.value.cause
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        with pytest.raises(SafetyError):
            run_replay(dog, bad)
        assert dog.stats.bytes_sent == 0
        dog._stopped_clean = True  # nothing moved: skip the exit stop to see zero bytes
    time.sleep(0.05)
    assert emulator.received == []


def report_numbers(capsys, title, report, received_t):
    p50, p99, worst = report.jitter_ms()
    e50, e99, emax = jitter_stats_ms(np.diff(received_t) - PERIOD)
    with capsys.disabled():
        print(
            f"\n[{title}] driver send period error p50 {p50:.3f} / p99 {p99:.3f} / max "
            f"{worst:.3f} ms; emulator receive p50 {e50:.3f} / p99 {e99:.3f} / max {emax:.3f} ms;"
            f" heartbeats {report.heartbeats}, retries {report.heartbeat_retries}"
        )
    return p99, e99


@pytest.mark.realtime
def test_replay_delivers_the_planned_trajectory_at_the_period(emulator, capsys):
    plan = small_plan(duration_s=2.0)
    with Dogzilla(emulator.path) as dog:
        report = run_replay(dog, plan, link_timeout_s=WALK_LINK_TIMEOUT_S)
    time.sleep(0.05)
    assert report.completed and report.sent == plan.n_samples and report.stop_sent
    frames = emulator.writes(registers.LEG_POS)
    assert len(frames) == plan.n_samples
    for k, received in enumerate(frames):
        error = np.abs(decode_by_hand(received.frame.data) - plan.feet_mm[k])
        assert np.all(error <= HALF_STEP + 1e-9), f"sample {k}"
    assert [r.frame.address for r in emulator.writes()[-5:]] == STOP_AND_STAND
    t = np.array([r.t for r in frames])
    # drift-free: the whole run lasts (N - 1) periods (absolute deadlines)
    # (a relative sleep(period) would add each tick's ms of work to every period; under load
    # only the first and last frames' arrival enters: one of them 4 ms late fails it)
    assert abs((t[-1] - t[0]) - (len(t) - 1) * PERIOD) < 0.004
    p99, e99 = report_numbers(capsys, "replay", report, t)
    # the typical sample keeps the period; a median, so a loaded machine's stalls do not enter
    assert np.median(np.abs(np.diff(t) - PERIOD)) < 0.002
    # a sample 10 ms late squeezes the next 34 ms step into 24 ms (1.4x the planned servo
    # speed); of ~70 intervals p99 is about the second worst: load 8 gave 5.6-15.6 ms at 20 ms
    # with the MuJoCo body (docs/results/wire-replay.md)
    assert p99 < 0.010 * 1000 and e99 < 0.010 * 1000  # loose: a loaded 2-core machine


def test_per_byte_replay_and_speed_selection(emulator):
    plan = small_plan(duration_s=0.3, ramp_s=0.0)
    with Dogzilla(emulator.path, per_byte=True, handle_signals=False) as dog:
        report = run_replay(dog, plan, link_timeout_s=WALK_LINK_TIMEOUT_S)
    time.sleep(0.05)
    assert report.completed, report.reason
    last_bytes = [r for r in emulator.writes() if r.frame.address == 0x4B]
    assert len(last_bytes) == plan.n_samples
    assert all(len(r.frame.data) == 1 for r in emulator.writes(0x40))


def test_replay_finishes_with_five_percent_corrupted_replies(make_emulator, capsys):
    emu = make_emulator(corrupt=0.05, seed=5)
    plan = small_plan(duration_s=1.5)
    with Dogzilla(emu.path) as dog:
        report = run_replay(dog, plan, link_timeout_s=WALK_LINK_TIMEOUT_S)
    time.sleep(0.05)
    assert report.completed, report.reason
    assert report.heartbeat_retries > 0 and emu.fault_counts[1] > 0
    assert len(emu.writes(registers.LEG_POS)) == plan.n_samples
    report_numbers(capsys, "replay, 5% corrupted replies", report,
                   [r.t for r in emu.writes(registers.LEG_POS)])  # fmt: skip


@pytest.mark.realtime
def test_default_budget_rides_out_a_short_hiccup_at_a_short_period(emulator):
    # A robot (or a loaded PC's emulator) that says nothing for 60 ms at a 34 ms period
    # is late, not gone: the default budget has a 0.1 s floor (0.9 P - c alone is 25.6 ms,
    # and a CI run once lost a replay to a 52 ms gap this way).
    plan = small_plan(duration_s=1.0)
    gap = []

    def hiccup(k):
        if k == 10:
            emulator.silent = True
            gap.append(time.monotonic())
        elif gap and emulator.silent and time.monotonic() - gap[0] >= 0.06:
            emulator.silent = False

    with Dogzilla(emulator.path, handle_signals=False) as dog:
        report = run_replay(dog, plan, on_sample=hiccup)
    # the 0.1 s floor rides out a gap of 2 periods; from the last reply (17 ms before the gap)
    # to the reply after sample 12 is ~85 ms of the 100: ~15 ms of our own lateness fails it
    assert report.completed, report.reason
    assert report.heartbeat_failures >= 1  # the hiccup was seen


def test_default_budget_at_a_short_period_is_the_floor():
    assert default_link_timeout(0.034) == pytest.approx(0.1)
    assert default_link_timeout(0.02) == pytest.approx(0.1)
    assert default_link_timeout(0.2) == pytest.approx(0.9 * 0.2 - 0.005)


@pytest.mark.realtime
def test_silent_robot_stops_the_replay_within_one_period(emulator, capsys):
    # a long period, so that the machine's own scheduling is small against it (the
    # silence at several phases: test_deploy_link_loss.py)
    period = 0.1
    plan = plan_replay(GaitParams(period_s=1.0), period, duration_s=3.0, ramp_s=0.2)
    onset = []

    def go_silent(k):
        if k == 15:
            emulator.silent = True
            onset.append(time.monotonic())

    with Dogzilla(emulator.path) as dog:
        report = run_replay(dog, plan, on_sample=go_silent)
    time.sleep(0.05)
    assert not report.completed
    assert "no reply from the robot" in report.reason
    latency = report.stop_t - onset[0]
    after = [t for t in report.send_times if t > onset[0]]
    with capsys.disabled():
        print(
            f"\n[silent robot] stop {1000 * latency:.1f} ms after the silence began "
            f"(period {1000 * period:.0f} ms); {len(after)} sample(s) sent meanwhile"
        )
    # a robot gone silent walks blind for at most a period; the last reply came ~50 ms before
    # the onset, so the stop is due ~55 ms after it: 45 ms left for our lateness under load
    assert latency <= period
    assert len(after) <= 1
    assert report.stop_sent
    assert [r.frame.address for r in emulator.writes()[-5:]] == STOP_AND_STAND
    assert report.sent < plan.n_samples


@pytest.mark.realtime
def test_vanishing_port_stops_the_replay_within_one_period(emulator):
    plan = small_plan()
    onset = []

    def unplug(k):
        if k == 10:
            emulator.close_port()
            onset.append(time.monotonic())

    with Dogzilla(emulator.path) as dog:
        report = run_replay(dog, plan, link_timeout_s=WALK_LINK_TIMEOUT_S, on_sample=unplug)
    assert not report.completed
    assert emulator.path in report.reason and "failed" in report.reason
    # a vanished port ends the replay at the next write or read, not at a budget; that read
    # follows the sample at once, so only our lateness (ms under load) counts against 39 ms
    assert report.stop_t - onset[0] <= PERIOD + 0.005
    assert not report.stop_sent and "could not send stop/stand" in report.stop_message


def test_sigint_during_replay_stops_and_stands(emulator):
    plan = small_plan()

    def interrupt(k):
        if k == 5:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        with Dogzilla(emulator.path) as dog:
            run_replay(dog, plan, link_timeout_s=WALK_LINK_TIMEOUT_S, on_sample=interrupt)
    time.sleep(0.05)
    assert [r.frame.address for r in emulator.writes()[-5:]] == STOP_AND_STAND
    assert len(emulator.writes(registers.LEG_POS)) < plan.n_samples


def test_deploy_command_checks_battery_and_model_hash(make_emulator, gait_file, monkeypatch,
                                                      capsys):  # fmt: skip
    emu = make_emulator(VirtualDogzilla(battery=10))
    path = gait_file()
    args = ["deploy", str(path), "--port", emu.path, "--settle", "0", "--ramp", "0"]
    assert cli.main(args + ["--duration", "0.1"]) == 2
    assert "battery at 10 %, below the 20 % minimum" in capsys.readouterr().err
    assert emu.writes(registers.LEG_POS) == []

    monkeypatch.setattr("dogzilla_gait.policies.gait_file.model_hash", lambda: "abc123")
    tuned = gait_file("tuned.json", model_hash="fff000")
    assert cli.main(["deploy", str(tuned), "--dry-run", "--duration", "0.1"]) == 2
    assert "tuned on model fff000, this install has abc123" in capsys.readouterr().err
    assert cli.main(["deploy", str(tuned), "--dry-run", "--duration", "0.1",
                     "--allow-model-mismatch"]) == 0  # fmt: skip
    assert "replaying anyway" in capsys.readouterr().err
    same = gait_file("same.json", model_hash="abc123")
    assert cli.main(["deploy", str(same), "--dry-run", "--duration", "0.1"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_deploy_command_replays_on_the_emulator(emulator, gait_file, capsys):
    path = gait_file(period_s=1.5)
    code = cli.main(["deploy", str(path), "--port", emulator.path, "--settle", "0",
                     "--ramp", "0.1", "--duration", "0.5",
                     "--link-timeout", str(WALK_LINK_TIMEOUT_S)])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    assert "robot on" in out and "battery 80 %" in out
    assert "period error p50" in out and "stop and stand sent" in out
    assert "the robot confirmed: speeds 0" in out.strip().splitlines()[-1]
    time.sleep(0.05)
    assert len(emulator.writes(registers.LEG_POS)) == round(0.5 / PERIOD) + 2 * round(0.1 / PERIOD)


class _FoldedLegBody(KinematicBody):
    """A robot whose RL leg stays folded after the stand command (held, blocked)."""

    def stand(self, t_s: float) -> None:
        super().stand(t_s)
        self._servo[2] = [0.0, 48.0, 60.0]


def test_deploy_ramps_from_the_feet_read_back_after_stand(emulator, gait_file, capsys):
    path = gait_file(period_s=1.5)
    args = ["deploy", str(path), "--port", emulator.path, "--settle", "0", "--ramp", "0.1",
            "--duration", "0.2"]  # fmt: skip
    assert cli.main(args) == 0
    # 48 and 14 deg come back as 47.8 and 13.9 deg through the motor-angle bytes, so
    # the feet read back stand (-8.9, 0, 106.4) mm: 9.0 mm from (0, 0, 105)
    assert "standing: feet within 9.0 mm of the default stance" in capsys.readouterr().out
    time.sleep(0.05)
    first = decode_by_hand(emulator.writes(registers.LEG_POS)[0].frame.data)
    expected = measured_stance(np.tile([0.0, 48.0, 14.0], (4, 1)))
    # the reset pose read back through the motor-angle bytes (~0.6 deg steps), then
    # sent through the LEG_POS bytes
    np.testing.assert_allclose(first, expected, atol=1.0)
    assert np.abs(first[:, 0] - expected[:, 0]).max() < np.abs(first[:, 0]).min()
    n = len(emulator.writes(registers.LEG_POS))
    assert cli.main(args + ["--assume-stance"]) == 0
    time.sleep(0.05)
    first = decode_by_hand(emulator.writes(registers.LEG_POS)[n].frame.data)
    assert np.all(np.abs(first - [0.0, 0.0, 105.0]) <= HALF_STEP + 1e-9), first


def test_deploy_refuses_a_robot_that_is_not_standing(make_emulator, gait_file, capsys):
    emu = make_emulator(VirtualDogzilla(_FoldedLegBody()))
    args = ["deploy", str(gait_file()), "--port", emu.path, "--settle", "0", "--duration", "1"]
    assert cli.main(args) == 2
    assert "RL foot" in capsys.readouterr().err
    time.sleep(0.05)
    assert emu.writes(registers.LEG_POS) == []
    assert [r.frame.address for r in emu.writes()[-5:]] == STOP_AND_STAND


def test_speed_picks_the_gait_of_the_nearest_target_speed(gait_file, capsys):
    table = [
        {"target_speed_mps": 0.05, "xs_mm": -10.0, "xg_mm": 10.0, "zm_mm": 15.0,
         "beta": 0.75, "period_s": 1.0},
        {"target_speed_mps": 0.1, "xs_mm": -30.0, "xg_mm": 30.0, "zm_mm": 15.0,
         "beta": 0.75, "period_s": 2.0},
    ]  # fmt: skip
    path = gait_file("table.json", per_speed=table)
    # continuous gait: stride = stroke / beta (thesis eq. 13), speed = stride / T
    for speed, expected in ((0.12, 0.060 / 0.75 / 2.0), (0.04, 0.020 / 0.75)):
        args = ["deploy", str(path), "--dry-run", "--speed", str(speed), "--ramp", "0"]
        assert cli.main(args) == 0
        out, err = capsys.readouterr()
        assert f"{expected:.3f} m/s" in out and "nearest in the table" not in err
    # far from every row: still the nearest row, but the user is told
    assert cli.main(["deploy", str(path), "--dry-run", "--speed", "0.3", "--ramp", "0"]) == 0
    err = capsys.readouterr().err
    assert "tuned for 0.100 m/s is the nearest in the table (0.050, 0.100 m/s)" in err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--speed", "-0.1"], "not a forward speed"),
        (["--speed", "nan"], "not a forward speed"),
        (["--duration", "1e9"], "more than 3600 s"),
        (["--cycles", "1e6"], "more than 3600 s"),
        (["--ramp", "1e9"], "outside [0, 60] s"),
    ],
)
def test_absurd_replay_requests_are_refused_before_any_byte(gait_file, capsys, args, message):
    path = gait_file("gait.json")
    assert cli.main(["deploy", str(path), "--port", "loop://", *args]) == 2
    out, err = capsys.readouterr()
    assert message in err and "Traceback" not in err
    assert " s  55 00" not in out  # nothing planned was printed or sent


@pytest.mark.realtime
def test_garbled_link_stops_the_replay(emulator):
    plan = small_plan()

    def garble(k):
        if k == 5:
            emulator.faults.corrupt = 1.0  # every reply byte from now on

    with Dogzilla(emulator.path) as dog:
        report = run_replay(
            dog, plan, link_timeout_s=WALK_LINK_TIMEOUT_S, garbled_timeout_s=0.2, on_sample=garble
        )
    time.sleep(0.05)
    assert not report.completed and "only corrupted ones" in report.reason
    # stopped within the 0.2 s garbled budget plus 50 ms (in samples); a stall of ours over
    # 2 periods restarts the budget (not the robot's fault), so only a > 68 ms stall breaks it
    assert 5 < report.sent <= 6 + round(0.25 / PERIOD)
    assert [r.frame.address for r in emulator.writes()[-5:]] == STOP_AND_STAND


def test_the_row_speed_picks_is_checked_for_steps_the_servos_can_follow(gait_file, capsys):
    # Row 0.2 m/s crosses 60 mm in a sixteenth of its 1 s period: a 38 mm step per 34 ms
    # sample; the default gait and row 0.05 m/s are slow enough.
    table = [
        {"target_speed_mps": 0.05, "xs_mm": -10.0, "xg_mm": 10.0, "zm_mm": 15.0,
         "beta": 0.75, "period_s": 2.0},
        {"target_speed_mps": 0.2, "xs_mm": -30.0, "xg_mm": 30.0, "zm_mm": 15.0,
         "beta": 0.75, "period_s": 1.0},
    ]  # fmt: skip
    path = gait_file("table.json", per_speed=table)
    args = ["deploy", str(path), "--dry-run", "--duration", "1"]
    assert cli.main(args + ["--speed", "0.05"]) == 0
    capsys.readouterr()
    assert cli.main(args + ["--speed", "0.2"]) == 2
    out, err = capsys.readouterr()
    assert "the servo follows at most 20.4 deg" in err and " s  55 00" not in out


@pytest.mark.realtime
def test_the_heartbeat_is_two_reads_per_period_after_the_sample_and_half_way(emulator, capsys):
    plan = small_plan(duration_s=2.0)
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        report = run_replay(dog, plan, link_timeout_s=WALK_LINK_TIMEOUT_S)
    time.sleep(0.05)
    assert report.completed, report.reason
    # counted on the emulator's side of the wire: what the robot was asked between the
    # first and the last sample
    frames = [
        r for r in emulator.received if r.frame.address in (registers.LEG_POS, registers.BATTERY)
    ]
    kinds = [r.frame.address for r in frames]
    first, last = (
        kinds.index(registers.LEG_POS),
        len(kinds) - 1 - kinds[::-1].index(registers.LEG_POS),
    )
    during = frames[first : last + 1]
    reads = [r for r in during if r.frame.mode == protocol.MODE_READ]
    span_s = during[-1].t - during[0].t
    with capsys.disabled():
        print(
            f"\n[heartbeat] {len(reads)} battery reads for {plan.n_samples} samples in "
            f"{span_s:.2f} s: {len(reads) / span_s:.1f} reads/s "
            f"({report.heartbeat_retries} retries)"
        )
    # two reads per period (none after the last sample); more only for a retry or, on a
    # loaded machine, a confirmation read after a reply came too late
    assert len(reads) <= 2 * (plan.n_samples - 1) + report.heartbeat_retries + 2
    # nearly every gap between two samples holds exactly two reads: one right after the
    # sample, one at the half period
    legs = [i for i, r in enumerate(during) if r.frame.address == registers.LEG_POS]
    between = np.diff(legs) - 1
    # a late reply (one more read) or a late wake (no room for one) changes a tick: under load
    # up to a tenth of them may
    assert np.mean(between == 2) >= 0.9
    second = [during[i + 2].t - during[i].t for i, n in zip(legs, between) if n == 2]
    # the read at the half period, not anywhere in it; a median, so late ticks do not enter
    assert np.median(second) == pytest.approx(PERIOD / 2, abs=0.003)
