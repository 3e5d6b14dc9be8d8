"""Link loss within one period: a robot that falls silent is stopped for within one
sample period of its last reply, measured on the emulator's side of the wire.

The silence begins where the emulator says (its ``--silent-after`` / ``--silent-file``
faults); the detection time is from the emulator's last answered request (it replies at
once, so no byte can reach deploy after that) to the moment deploy begins to send stop.
The sample period is long (0.2 s) so that this machine's own scheduling, a few ms under
load, is small against the period, not against a fixed margin.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from conftest import REPO, THESIS_GAIT
from test_deploy_cli import start_emulator, stop_process

from dogzilla_gait.deploy.replay.loop import run_replay
from dogzilla_gait.deploy.replay.plan import plan_replay
from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.policies.gait import GaitParams

PERIOD_S = 0.2
STOP_ADDRESSES = (registers.VX, registers.VY, registers.MARK_TIME, registers.VYAW, registers.STAND)

pytestmark = pytest.mark.realtime


def last_answered_read_t(received) -> float:
    """Emulator time of the last read request it answered (not silent)."""
    return max(r.t for r in received if r.frame.mode == protocol.MODE_READ and not r.silent)


@pytest.mark.parametrize("phase", [0.05, 0.3, 0.55, 0.8])
def test_a_silent_robot_is_stopped_for_within_one_period(make_emulator, phase, capsys):
    # the silence begins at several phases of the period (the replay starts about when
    # the port opens, so the phase is only roughly the parameter, but it differs)
    emu = make_emulator(silent_after_s=1.0 + phase * PERIOD_S)
    params = GaitParams(xs_mm=-25.0, xg_mm=25.0, zm_mm=12.0, period_s=1.0)
    plan = plan_replay(params, PERIOD_S, duration_s=3.0, ramp_s=0.2)
    with Dogzilla(emu.path, handle_signals=False) as dog:
        report = run_replay(dog, plan)
    assert not report.completed and "no reply from the robot" in report.reason
    detection_s = report.stop_t - last_answered_read_t(emu.received)
    with capsys.disabled():
        print(
            f"\n[link loss, phase {phase}] stop {1000 * detection_s:.1f} ms after the last "
            f"reply = {detection_s / PERIOD_S:.2f} periods of {1000 * PERIOD_S:.0f} ms"
        )
    # not before the budget (0.9 P less a 5 ms confirmation read), and within one period
    # (a silent robot walks blind for at most a period); measured 176 ms (deploy README, "Link
    # loss"): 24 ms left for our own lateness, which was 14 ms under load 9
    assert 0.8 * PERIOD_S < detection_s <= PERIOD_S
    assert report.stop_sent


def recorded(record) -> list:
    if not record.exists():
        return []
    return [json.loads(line) for line in record.read_text().splitlines() if line.endswith("}")]


def test_deploy_stops_within_one_period_when_the_silent_file_appears(tmp_path):
    record = tmp_path / "record.jsonl"
    flag = tmp_path / "silent"
    proc, path = start_emulator("--silent-file", str(flag), "--record", str(record))
    try:
        deploy = subprocess.Popen(
            [sys.executable, "-m", "dogzilla_gait", "deploy", str(THESIS_GAIT), "--port", path,
             "--settle", "0", "--ramp", "0.2", "--duration", "30", "--period", str(PERIOD_S)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO),
        )  # fmt: skip
        # the robot falls silent once the replay is under way (ten samples received)
        while sum(f["address"] == registers.LEG_POS for f in recorded(record)) < 10:
            assert deploy.poll() is None, deploy.communicate()
            time.sleep(0.01)
        flag.touch()
        _, err = deploy.communicate(timeout=60)
    finally:
        stop_process(proc)
    assert deploy.returncode != 0 and "no reply from the robot" in err
    frames = recorded(record)
    answered = [f["t"] for f in frames if f["mode"] == protocol.MODE_READ and not f["silent"]]
    stops = [f for f in frames if f["silent"] and f["address"] in STOP_ADDRESSES]
    assert [f["address"] for f in stops[:5]] == list(STOP_ADDRESSES)
    detection_s = stops[0]["t"] - max(answered)  # until the first stop frame arrived
    # as above, through the CLI, plus the first stop frame's trip to the emulator process
    assert 0.8 * PERIOD_S < detection_s <= PERIOD_S, detection_s
