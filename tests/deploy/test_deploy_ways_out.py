"""Every way a deploy on the robot's Pi ends, through a real pty against the emulator.

Each test is a row of the table "Ways out" in dogzilla_gait/deploy/README.md.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import select
import signal
import subprocess
import sys
import termios
import time

import pytest
from conftest import REPO
from test_deploy_cli import run_cli, start_emulator, stop_process

from dogzilla_gait.deploy.replay.loop import run_replay
from dogzilla_gait.deploy.replay.plan import plan_replay
from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla
from dogzilla_gait.errors import LinkError, SafetyError
from dogzilla_gait.policies.gait import GaitParams

STOP_AND_STAND = [registers.VX, registers.VY, registers.MARK_TIME, registers.VYAW, registers.STAND]


# These tests are about the ways out, not link supervision: tolerate a loaded machine's
# stalls of the emulator (a silence of one period would end the replay early otherwise).
LINK_TIMEOUT_S = "0.3"


def deploy_args(gait, port, *extra):
    return [sys.executable, "-m", "dogzilla_gait", "deploy", str(gait), "--port", port,
            "--settle", "0", "--ramp", "0.2", "--link-timeout", LINK_TIMEOUT_S, *extra]  # fmt: skip


def start_deploy(gait, port, *extra, **popen):
    options = dict(stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    options.update(popen)
    return subprocess.Popen(deploy_args(gait, port, *extra), cwd=str(REPO), **options)


def wait_for_output(stream, needle, timeout_s=30.0):
    """Read a child's pipe until ``needle`` came; return what was read.

    Reads the file descriptor itself: a text stream's readline may buffer the following
    lines too, and select() would then wait for output that has already arrived.
    """
    seen = b""
    fd = stream.fileno()
    end = time.monotonic() + timeout_s
    while needle.encode() not in seen and time.monotonic() < end:
        if select.select([fd], [], [], 0.5)[0]:
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            seen += chunk
    assert needle.encode() in seen, f"{needle!r} never came; read {seen!r}"
    return seen.decode()


def wait_for_samples(record, n=5, timeout_s=30.0):
    """Wait until the emulator has received ``n`` LEG_POS frames: the replay is under way."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        text = record.read_text() if record.exists() else ""
        if text.count(f'"address": {registers.LEG_POS},') >= n:  # the last line may be half written
            return
        time.sleep(0.02)
    raise AssertionError(f"fewer than {n} samples arrived")


def recorded(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def write_addresses(frames):
    return [f["address"] for f in frames if f["mode"] in protocol.WRITE_MODES]


@pytest.fixture
def slow_gait(gait_file):
    """The thesis gait at a 1.5 s period: every step one the servos can follow."""
    return gait_file("slow.json", period_s=1.5)


def test_a_second_deploy_is_refused_sends_nothing_and_the_first_finishes(tmp_path, slow_gait):
    record = tmp_path / "record.jsonl"
    emulator, path = start_emulator("--record", str(record))
    try:
        first = start_deploy(slow_gait, path, "--duration", "5")
        wait_for_output(first.stdout, "standing:")
        second = run_cli("deploy", str(slow_gait), "--port", path, "--settle", "0",
                         "--duration", "1")  # fmt: skip
        out, err = first.communicate(timeout=30)
    finally:
        stop_process(emulator)
    assert second.returncode == 2, second.stderr
    assert f"{path} is in use by PID {first.pid} (" in second.stderr
    assert "dogzilla_gait deploy" in second.stderr and "Traceback" not in second.stderr
    assert "robot on" not in second.stdout
    assert first.returncode == 0, err
    assert re.search(r"sent (\d+)/\1 samples", out)
    frames = recorded(record)
    # Every frame is the first deploy's: its battery reads (one before the replay, then the
    # heartbeats and their retries), one stand before, stop and stand once after.
    beats = re.search(r"heartbeat reads (\d+) \((\d+) retries", out)
    reads = [
        f for f in frames if f["mode"] == protocol.MODE_READ and f["address"] == registers.BATTERY
    ]
    assert len(reads) == 1 + int(beats[1]) + int(beats[2])
    assert [a for a in write_addresses(frames) if a != registers.LEG_POS] == [
        registers.STAND
    ] + STOP_AND_STAND
    assert "the robot confirmed" in out.strip().splitlines()[-1]


def test_a_second_driver_in_one_process_is_refused_and_a_stale_lock_is_taken(emulator, lock_dir):
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        with pytest.raises(LinkError, match=f"in use by PID {os.getpid()}"):
            Dogzilla(emulator.path, handle_signals=False)
        lock = lock_dir / ("LCK.." + emulator.path[len("/dev/") :].replace("/", "_"))
        assert lock.read_text() == f"{os.getpid():10d}\n"  # the UUCP convention
        assert dog.read_battery() == 80
    assert not lock.exists()
    # A lock file left by a process that is gone (a deploy killed with SIGKILL).
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    lock.write_text(f"{int(gone):10d}\n")
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        assert dog.read_battery() == 80
        assert lock.read_text() == f"{os.getpid():10d}\n"


def test_a_port_locked_by_another_program_without_a_lock_file_is_refused(emulator):
    # flock held by another process (what pyserial's exclusive=True takes), no lock file
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time; fd = os.open(sys.argv[1], "
         "os.O_RDWR | os.O_NOCTTY); fcntl.flock(fd, fcntl.LOCK_EX); print('locked', "
         "flush=True); time.sleep(30)", emulator.path],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(LinkError, match=f"in use by PID {holder.pid}"):
            Dogzilla(emulator.path, handle_signals=False)
    finally:
        holder.kill()
        holder.wait()
    time.sleep(0.05)
    assert emulator.received == []


def deploy_then(tmp_path, gait, act):
    """The emulator (recording every frame) and a 20 s deploy of ``gait`` into it; once
    the robot walks, ``act(deploy)``; ``(deploy, out, err, record)`` after deploy ends."""
    record = tmp_path / "record.jsonl"
    emulator, path = start_emulator("--record", str(record))
    try:
        deploy = start_deploy(gait, path, "--duration", "20")
        wait_for_output(deploy.stdout, "standing:")
        wait_for_samples(record)
        act(deploy)
        out, err = deploy.communicate(timeout=30)
    finally:
        stop_process(emulator)
    return deploy, out, err, record


@pytest.mark.parametrize(
    "sig", [signal.SIGHUP, signal.SIGQUIT, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name
)
def test_a_session_ending_signal_stops_and_stands(tmp_path, slow_gait, sig):
    deploy, out, err, record = deploy_then(tmp_path, slow_gait, lambda d: d.send_signal(sig))
    assert deploy.returncode == 128 + sig, out + err
    assert "Traceback" not in err
    assert f"stopped by {signal.Signals(sig).name}" in err.strip().splitlines()[-1], out + err
    assert "the robot confirmed" in err
    writes = write_addresses(recorded(record))
    assert writes[-5:] == STOP_AND_STAND
    assert 0 < writes.count(registers.LEG_POS) < 20 / 0.034


def test_a_terminal_hang_up_stops_and_stands(tmp_path, slow_gait):
    """deploy runs in its own session with a pty as its controlling terminal (as under ssh);
    closing the pty's master is the hang-up: the kernel sends SIGHUP."""
    record = tmp_path / "record.jsonl"
    errors = tmp_path / "stderr.txt"
    emulator, path = start_emulator("--record", str(record))
    master, slave = os.openpty()
    terminal = os.ttyname(slave)
    try:
        with open(errors, "w") as err_file:
            deploy = start_deploy(
                slow_gait, path, "--duration", "20",
                stdin=slave, stdout=slave, stderr=err_file, text=False,
                start_new_session=True,
                preexec_fn=lambda: fcntl.ioctl(0, termios.TIOCSCTTY, 0),
            )  # fmt: skip
        os.close(slave)
        seen = b""
        end = time.monotonic() + 30
        while b"standing:" not in seen and time.monotonic() < end:
            if select.select([master], [], [], 0.5)[0]:
                seen += os.read(master, 1024)
        assert b"standing:" in seen, seen
        wait_for_samples(record)
        # the pty is deploy's controlling terminal (field 7 of /proc/PID/stat: tty_nr)
        with open(f"/proc/{deploy.pid}/stat") as stat:
            tty_nr = int(stat.read().rsplit(")", 1)[1].split()[4])
        assert tty_nr == os.stat(terminal).st_rdev
        os.close(master)  # the terminal closes
        deploy.wait(timeout=30)
    finally:
        stop_process(emulator)
    err = errors.read_text()
    assert deploy.returncode == 128 + signal.SIGHUP, err
    assert "Traceback" not in err
    assert "stopped by SIGHUP (hang-up: the terminal or ssh session closed)" in err
    writes = write_addresses(recorded(record))
    assert writes[-5:] == STOP_AND_STAND
    assert 0 < writes.count(registers.LEG_POS) < 20 / 0.034


@pytest.mark.parametrize("second_after_s", [0.0, 0.01, 0.05, 0.2])
def test_a_second_ctrl_c_during_the_shutdown_gives_no_traceback(tmp_path, slow_gait,
                                                               second_after_s):  # fmt: skip

    def twice(deploy):
        deploy.send_signal(signal.SIGINT)
        time.sleep(second_after_s)
        deploy.send_signal(signal.SIGINT)

    deploy, out, err, record = deploy_then(tmp_path, slow_gait, twice)
    assert deploy.returncode == 128 + signal.SIGINT, (
        out,
        err,
        write_addresses(recorded(record))[-6:],
    )
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "stopped by SIGINT (Ctrl-C)" in err, out + err
    assert write_addresses(recorded(record))[-5:] == STOP_AND_STAND


@pytest.mark.realtime
def test_a_paused_deploy_says_so_instead_of_blaming_the_link(tmp_path, slow_gait):

    def pause(deploy):
        deploy.send_signal(signal.SIGSTOP)
        time.sleep(2.0)
        deploy.send_signal(signal.SIGCONT)

    deploy, out, err, record = deploy_then(tmp_path, slow_gait, pause)
    assert deploy.returncode == 2, err
    paused = re.search(r"deploy was paused for ([0-9.]+) s \(SIGSTOP or CPU starvation\)", err)
    # deploy reports the pause it measured; a lower bound: load only lengthens the pause
    assert paused and float(paused[1]) >= 1.9, err
    assert "garbled" not in err and "no reply" not in err and "Traceback" not in err
    assert write_addresses(recorded(record))[-5:] == STOP_AND_STAND


class _LosesTheFirstStop(VirtualDogzilla):
    """A robot that misses the first VX = 128 it is sent (a frame lost on the wire)."""

    lost = 0

    def handle(self, frame):
        if (
            frame.mode in protocol.WRITE_MODES
            and frame.address == registers.VX
            and frame.data == b"\x80"
        ):
            if not self.lost:
                self.lost += 1
                return None
        return super().handle(frame)


def test_a_lost_stop_frame_is_read_back_and_sent_again(make_emulator):
    emu = make_emulator(_LosesTheFirstStop())
    with Dogzilla(emu.path, handle_signals=False) as dog:
        dog.set_body_speed(vx=10.0)  # the firmware walks: VX = 128 + 128 * 10 / 25 = 179
        outcome = dog.safe_stop()
    assert outcome.confirmed and outcome.attempts == 2, outcome
    assert "2 times" in outcome.message and "the robot confirmed" in outcome.message
    assert emu.robot.memory[registers.VX] == 128
    assert len(emu.writes(registers.VX)) == 1 + 2  # the walk, the lost stop, the stop again


@pytest.mark.parametrize("fault", [dict(drop=1.0), dict(corrupt=1.0)])
def test_stop_and_stand_unconfirmed_when_no_reply_comes_through(make_emulator, fault, capsys):
    emu = make_emulator(**fault)  # every reply byte dropped or corrupted
    with Dogzilla(emu.path, handle_signals=False) as dog:
        t0 = time.monotonic()
        outcome = dog.safe_stop(confirm_s=0.5)
        spent = time.monotonic() - t0
    assert outcome.sent and not outcome.confirmed
    assert "the robot did NOT confirm" in outcome.message
    assert outcome.attempts == 2  # sent again once, at half the budget
    assert [r.frame.address for r in emu.writes()] == STOP_AND_STAND * 2
    with capsys.disabled():
        print(f"\n[stop confirmation, {fault}] gave up after {spent:.3f} s (budget 0.5 s)")


def test_stop_and_stand_confirmed_through_corrupted_replies(make_emulator):
    emu = make_emulator(corrupt=0.1, seed=3)  # a 20-byte reply survives 0.9**20 = 12 %
    with Dogzilla(emu.path, handle_signals=False) as dog:
        dog.set_body_speed(vx=10.0)
        retries = dog.stats.retries
        outcome = dog.safe_stop(confirm_s=3.0)
        retries = dog.stats.retries - retries
    assert emu.fault_counts[1] > 0 and retries > 0  # the read-backs went through faults
    assert outcome.confirmed, outcome
    assert emu.robot.memory[registers.VX] == 128 and emu.robot.memory[registers.MARK_TIME] == 0


def test_the_first_sample_is_checked_against_the_pose_read_back(emulator):
    # No ramp: the thesis gait starts with a front foot 35 mm ahead, 44 mm from the reset
    # pose the robot stands in; the plan alone is smooth, the start is not.
    thesis = GaitParams(xs_mm=-35.0, xg_mm=35.0, zm_mm=15.0, beta=0.75, period_s=4.0)
    plan = plan_replay(thesis, 0.034, duration_s=0.5, ramp_s=0.0)
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        dog.read_motor_angles()
        with pytest.raises(SafetyError, match=r"sample -1 -> 0: .* foot moves"):
            run_replay(dog, plan)
        dog._stopped_clean = True  # nothing moved: skip the exit stop to see zero writes
    time.sleep(0.05)
    assert emulator.writes() == []


def test_a_closed_output_pipe_does_not_stop_the_replay_half_way(tmp_path, slow_gait):
    # `deploy ... | head -1`: the reader goes away after the first line.
    record = tmp_path / "record.jsonl"
    emulator, path = start_emulator("--record", str(record))
    try:
        deploy = start_deploy(slow_gait, path, "--duration", "1")
        assert deploy.stdout.readline().startswith("gait ")
        deploy.stdout.close()
        err = deploy.stderr.read()
        deploy.wait(timeout=30)
    finally:
        stop_process(emulator)
    assert deploy.returncode == 0, err
    assert "Traceback" not in err
    writes = write_addresses(recorded(record))
    assert writes.count(registers.LEG_POS) == round(1 / 0.034) + 2 * round(0.2 / 0.034)
    assert writes[-5:] == STOP_AND_STAND
