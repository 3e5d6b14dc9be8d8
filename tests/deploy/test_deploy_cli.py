"""Subprocess smoke runs of ``emulate`` and ``deploy``, and the robot's import budget."""

from __future__ import annotations

import json
import select
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import REPO, THESIS_GAIT

from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.errors import LinkError
from tests import blocking

# The first LEG_POS frame of every replay: all feet at the stance (0, 0, 105) mm.
# x, y: 128 + 128 * 0 / L = 0x80; z: int(255 / 40 * 30) = 191 = 0xBF;
# CHK = 255 - (20 + 1 + 0x40 + 4 * (128 + 128 + 191)) % 256 = 0xAE
STANCE_FRAME = "55 00 14 01 40" + " 80 80 bf" * 4 + " ae 00 aa"


def run_cli(*args, env=None, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=str(REPO),
        env=env,
    )


def start_emulator(*args, env=None):
    proc = subprocess.Popen(
        [sys.executable, "-m", "dogzilla_gait", "emulate", "--pty", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=str(REPO),
        env=env,
    )
    ready, _, _ = select.select([proc.stdout], [], [], 20)
    assert ready, "the emulator printed nothing"
    first = proc.stdout.readline().split()
    assert first[0] == "PTY" and first[1].startswith("/dev/")
    return proc, first[1]


def stop_process(proc, sig=signal.SIGINT):
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, out, err


def deploy_into_emulator(emulator_args, gait, *deploy_args, settle_s=0.3, link_timeout_s=0.2):
    """``emulate --pty EMULATOR_ARGS`` and a deploy of ``gait`` into it (2 cycles, 0.5 s
    ramps, a silence budget generous for a loaded machine); ``(deploy result, emulator
    code, out, err)``."""
    proc, path = start_emulator(*emulator_args)
    try:
        result = run_cli(
            "deploy", str(gait), *deploy_args, "--port", path, "--cycles", "2", "--ramp", "0.5",
            "--settle", str(settle_s), "--link-timeout", str(link_timeout_s),
        )  # fmt: skip
    finally:
        code, out, err = stop_process(proc)
    return result, code, out, err


@pytest.fixture
def blocked_env(tmp_path):
    """mujoco, gymnasium and torch unimportable, as on the robot."""
    return blocking.blocked_env(tmp_path)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_emulate_serves_a_pty_until_a_signal(sig):
    proc, path = start_emulator("--battery", "55")
    try:
        with Dogzilla(path, handle_signals=False) as dog:
            assert dog.read_battery() == 55
    finally:
        code, out, err = stop_process(proc, sig)
    assert code == 0, err
    assert "received" in out and "Traceback" not in err


def test_dry_run_prints_the_frames_without_a_port():
    result = run_cli(
        "deploy", str(THESIS_GAIT), "--dry-run", "--duration", "0.2", "--ramp", "0.068"
    )
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert STANCE_FRAME in out
    assert "55 00 09 01 5d 01 97 00 aa" in out  # stand, before and after the gait
    assert "port not opened" in out
    lines = [line for line in out.splitlines() if " s  55 00" in line]
    # battery read, stand, 2 + 6 + 2 samples, 4 stop frames, stand
    assert len(lines) == 1 + 1 + 10 + 4 + 1
    assert "VYAW" in lines[-2] and "STAND" in lines[-1]


def test_bad_gait_file_is_one_line_naming_the_field(gait_file):
    bad = gait_file("bad.json", xs_mm=-50.0)
    result = run_cli("deploy", str(bad), "--port", "/dev/null", "--dry-run")
    assert result.returncode != 0
    err_lines = result.stderr.strip().splitlines()
    assert err_lines[0].startswith("dogzilla-gait: error:") and "xs_mm" in err_lines[0]
    assert all(line.startswith(("dogzilla-gait:", "  fix:")) for line in err_lines)
    assert "Traceback" not in result.stderr


@pytest.mark.realtime
def test_replay_stops_when_the_emulator_goes_silent(tmp_path):
    # deploy's start (python, imports, port, stand) must reach the replay within the 1.2 s
    record = tmp_path / "record.jsonl"
    proc, path = start_emulator("--silent-after", "1.2", "--record", str(record))
    try:
        result = run_cli(
            "deploy", str(THESIS_GAIT), "--port", path, "--settle", "0", "--ramp", "0.2",
            "--duration", "4",
        )  # fmt: skip
    finally:
        stop_process(proc)
    assert result.returncode != 0
    assert "replay stopped early: no reply from the robot" in result.stderr
    assert "Traceback" not in result.stderr
    frames = [json.loads(line) for line in record.read_text().splitlines()]
    writes = [f for f in frames if f["mode"] in protocol.WRITE_MODES]
    assert [w["address"] for w in writes[-5:]] == [
        registers.VX,
        registers.VY,
        registers.MARK_TIME,
        registers.VYAW,
        registers.STAND,
    ]
    assert writes[-1]["silent"]  # sent after the silence began, as the last frames
    leg = [f for f in writes if f["address"] == registers.LEG_POS]
    assert 0 < len(leg) < 4 / 0.034


def test_sim_flag_needs_the_model(blocked_env):
    result = run_cli("emulate", "--pty", "--sim", env=blocked_env)
    assert result.returncode != 0
    assert "PTY" not in result.stdout
    assert "cannot be imported" in result.stderr and "Traceback" not in result.stderr


def test_deploy_path_runs_without_mujoco_gymnasium_torch(blocked_env):
    check = subprocess.run(
        [sys.executable, "-c", "import mujoco"], capture_output=True, text=True, env=blocked_env
    )
    assert check.returncode != 0 and "blocked" in check.stderr  # the blocker does block
    script = textwrap.dedent(
        f"""
        import sys
        from dogzilla_gait import cli
        assert cli.main(["deploy", {str(THESIS_GAIT)!r}, "--dry-run", "--duration", "0.1"]) == 0
        from dogzilla_gait.emulator.pty_emulator import PtyEmulator
        from dogzilla_gait.deploy.wire.driver import Dogzilla
        from dogzilla_gait.deploy.replay.plan import plan_replay
        from dogzilla_gait.deploy.replay.loop import run_replay
        from dogzilla_gait.policies.gait_file import load_gait_file
        plan = plan_replay(load_gait_file({str(THESIS_GAIT)!r}).params, 0.034,
                           duration_s=0.3, ramp_s=0.1)
        with PtyEmulator() as emu:
            with Dogzilla(emu.path) as dog:
                report = run_replay(dog, plan, link_timeout_s=0.2)  # a loaded PC's replies
        assert report.completed, report.reason
        for name in ("mujoco", "gymnasium", "torch"):
            assert name not in sys.modules, name
        print("OK", report.sent)
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=blocked_env,
        timeout=60, cwd=str(REPO),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-2:] == ["OK", str(round(0.3 / 0.034) + 2 * round(0.1 / 0.034))]


def test_deploy_sources_are_python_3_8():
    vermin = shutil.which("vermin") or str(Path(sys.executable).with_name("vermin"))
    if not Path(vermin).exists():
        pytest.skip("vermin is not installed")
    deploy = REPO / "dogzilla_gait" / "deploy"
    result = subprocess.run(
        [vermin, "-t=3.8-", "--violations", "--eval-annotations", "--no-tips", str(deploy)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    for source in deploy.glob("*.py"):
        text = source.read_text()
        assert "from __future__ import annotations" in text, source.name


@pytest.mark.realtime
def test_sigusr1_toggles_silence():
    # every reply within 50 ms (retries=0), and the signal handled within 0.2 s
    proc, path = start_emulator()
    try:
        with Dogzilla(path, timeout_s=0.05, retries=0, handle_signals=False) as dog:
            assert dog.read_battery() == 80
            proc.send_signal(signal.SIGUSR1)
            time.sleep(0.2)
            with pytest.raises(LinkError, match="no reply"):
                dog.read_battery()
            proc.send_signal(signal.SIGUSR1)
            time.sleep(0.2)
            assert dog.read_battery() == 80
    finally:
        code, _, err = stop_process(proc)
    assert code == 0, err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--delay", "-1"], "--delay -1.0 is not a time"),
        (["--silent-after", "nan"], "--silent-after nan is not a time"),
        (["--duration", "-1"], "--duration -1.0 is not a time"),
        (["--drop", "2"], "is not a fraction"),
        (["--record", "/nonexistent-dir/x.jsonl"], "cannot open --record"),
    ],
)
def test_emulate_bad_options_are_one_line_errors_before_the_pty(args, message):
    result = run_cli("emulate", "--pty", "--duration", "5", *args)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert "PTY " not in result.stdout
