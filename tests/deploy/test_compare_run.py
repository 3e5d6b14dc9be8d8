"""``deploy --log`` through the wire, and ``compare`` of its log against the model.

The robot is ``emulate --pty --sim --calibration TRUTH.json``: its servos are not the
nominal model's (kp x0.7, kv x1.3, delay +25 ms, deadband 0.01 rad), and only the serial
link tells the client about them. Its own ``--sim-log`` is the tape measure.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import REPO
from test_deploy_cli import run_cli, start_emulator, stop_process

# kp x0.7, kv x1.3, delay +25 ms (nominal 40 ms), deadband 0.01 rad.
HIDDEN = {"kp": 3.913, "kv": 0.0468, "delay_s": 0.065, "deadband_rad": 0.01}
TRUTH = {"schema_version": 1, "servos": {k: dict(HIDDEN) for k in ("shoulder", "thigh", "calf")}}
# A gait that walks forward in the model (tests/deploy/test_deploy_sim.py), 34 ms samples.
WALKING = dict(xs_mm=-20.0, xg_mm=20.0, zm_mm=15.0, beta=0.75, period_s=0.75)
PERIOD_S = 0.034
RAMP_S = 0.5
CYCLES = 2
N_SAMPLES = round(CYCLES * 0.75 / PERIOD_S) + 2 * round(RAMP_S / PERIOD_S)  # 44 + 2 x 15
MAX_RMSE_DEG = 1.0  # the requirement: with the truth, roll and pitch agree to 1 deg RMSE
# Line time of one read by hand at 115200 baud, 10 bits a byte, 1 ms gap after it:
# a float register is 9 bytes out (8 of frame + the count) and 12 in (8 + 4 data).
IMU_READS_MS = 3 * ((9 + 12) * 10 / 115200 * 1000 + 1.0)  # 8.47 ms
SERVO_READ_MS = (9 + 20) * 10 / 115200 * 1000 + 1.0  # 12 data bytes: 3.52 ms
# the replay's own tick: the block (20 bytes) and two heartbeat reads (9 out, 9 in each),
# three commands: 7.86 ms
TICK_MS = (20 + 2 * 9 + 2 * 9) * 10 / 115200 * 1000 + 3 * 1.0


def _env(lock_dir):
    return dict(os.environ, DOGZILLA_LOCK_DIR=str(lock_dir))


def _deploy_args(gait, port, log):
    return [
        "deploy", str(gait), "--port", port, "--cycles", str(CYCLES), "--ramp", str(RAMP_S),
        "--settle", "0.3", "--link-timeout", "0.2", "--log", str(log),
    ]  # fmt: skip


def _records(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def wire_run(tmp_path_factory):
    """One logged replay into a robot with the hidden servos, and its emulator's summary."""
    folder = tmp_path_factory.mktemp("wire")
    lock = folder / "lock"
    lock.mkdir()
    gait = folder / "walk.json"
    doc = json.loads((REPO / "configs" / "gaits" / "thesis.json").read_text())
    gait.write_text(json.dumps(dict(doc, **WALKING)))
    truth = folder / "TRUTH.json"
    truth.write_text(json.dumps(TRUTH))
    for attempt in range(3):  # a busy machine skips simulated time: walk again
        sim_log = folder / f"sim-{attempt}.json"
        log = folder / f"run-{attempt}.jsonl"
        proc, port = start_emulator(
            "--sim", "--calibration", str(truth), "--sim-log", str(sim_log), env=_env(lock)
        )
        try:
            result = run_cli(*_deploy_args(gait, port, log), env=_env(lock))
        finally:
            code, _, err = stop_process(proc)
        assert result.returncode == 0, result.stderr
        assert code == 0, err
        sim = json.loads(sim_log.read_text())
        if sim["skipped_commanded_s"] == 0:
            break
    else:
        pytest.fail("the emulator skipped simulated time in 3 walks: the tape is not judged")
    return {
        "folder": folder, "log": log, "truth": truth, "gait": gait, "lock": lock,
        "sim": sim, "deploy": result,
    }  # fmt: skip


@pytest.mark.realtime
def test_the_log_records_every_tick_with_the_imu_and_the_servos(wire_run):
    records = _records(wire_run["log"])
    header, ticks, end = records[0], records[1:-1], records[-1]
    assert header["type"] == "header" and header["schema_version"] == 1
    assert header["gait_file"] == str(wire_run["gait"]) and len(header["gait_sha256"]) == 64
    assert header["firmware"] and header["battery_pct"] == 80
    assert header["period_s"] == PERIOD_S
    assert len(header["start"]["servo_deg"]) == 4
    assert [t["k"] for t in ticks] == list(range(N_SAMPLES))
    assert all(t["type"] == "tick" and t["frames"] and len(t["feet_mm"]) == 4 for t in ticks)
    # every send on its own schedule, the reads after it and before the next deadline
    for tick in ticks:
        for read in (tick["imu"], tick["servo"]):  # None: no reply in time (a loaded machine)
            if read is not None:
                assert tick["t_s"] <= read["t_s"][0] <= read["t_s"][1]
                assert read["t_s"][1] <= tick["deadline_s"] + PERIOD_S
    # at 34 ms the servo read fits: the whole tick is 5.30 + 8.47 + 3.52 = 17.29 ms; a read
    # that got no reply before the next deadline (a loaded machine) is null and counted
    imu = sum(t["imu"] is not None for t in ticks)
    servo = sum(t["servo"] is not None for t in ticks)
    # most ticks have their reads: the 17.29 ms tick is half the 34 ms period, and under load
    # only the reads that miss the next deadline are lost
    assert imu >= N_SAMPLES / 2 and servo >= N_SAMPLES / 2
    assert end["type"] == "end" and end["completed"] is True and end["stop_sent"] is True
    assert (end["imu_reads"], end["servo_reads"]) == (imu, servo)
    assert end["missed_reads"] >= (N_SAMPLES - imu) + (N_SAMPLES - servo)
    assert any(frame[1].startswith("5500090" + "15d") for frame in end["stop_frames"])  # STAND
    printed = wire_run["deploy"].stdout
    budget_ms = TICK_MS + IMU_READS_MS + SERVO_READ_MS
    assert f"per tick = {budget_ms:.2f} ms" in printed


def _compare(wire_run, out, *extra):
    return run_cli(
        "compare", str(wire_run["log"]), "--out", str(out), *extra, env=_env(wire_run["lock"])
    )


def test_compare_with_the_truth_matches_and_the_nominal_model_does_not(wire_run, tmp_path):
    walked_m = wire_run["sim"]["distance_x_m"]  # the emulator's own tape measure
    truth = _compare(
        wire_run, tmp_path / "truth", "--calibration", str(wire_run["truth"]),
        "--distance-m", str(walked_m),
    )  # fmt: skip
    assert truth.returncode == 0, truth.stderr
    assert "roll (deg)" in truth.stdout and "speed (m/s)" in truth.stdout
    # the first line: the speed predicted, the speed walked (the tape's) and their ratio
    first = truth.stdout.splitlines()[0]
    assert first.startswith("speed: predicted ")
    with_truth = json.loads((tmp_path / "truth" / "compare.json").read_text())
    assert (tmp_path / "truth" / "compare.png").stat().st_size > 10_000
    nominal = _compare(wire_run, tmp_path / "nominal", "--distance-m", str(walked_m))
    assert nominal.returncode == 0, nominal.stderr
    without = json.loads((tmp_path / "nominal" / "compare.json").read_text())
    for axis in ("roll", "pitch"):
        assert with_truth["attitude"][axis]["rmse_deg"] <= MAX_RMSE_DEG
        assert without["attitude"][axis]["rmse_deg"] > 2 * with_truth["attitude"][axis]["rmse_deg"]
        assert without["attitude"][axis]["rmse_deg"] > 0.3
    assert with_truth["joints"]["all"]["rmse_deg"] < without["joints"]["all"]["rmse_deg"]
    # the model of the truth walks as far as the emulated robot did, the nominal one not
    speed = with_truth["speed"]
    assert speed["model_distance_m"] == pytest.approx(walked_m, rel=0.15)
    assert speed["robot_over_model"] == pytest.approx(1.0, rel=0.15)
    assert speed["robot_speed_mps"] == pytest.approx(walked_m / speed["duration_s"])
    assert f"walked {speed['robot_speed_mps']:.3f} m/s" in first
    assert f"predicted {speed['model_speed_mps']:.3f} m/s" in first
    assert f"walked/predicted {speed['robot_over_model']:.2f}" in first
    assert abs(without["speed"]["robot_over_model"] - 1.0) > abs(speed["robot_over_model"] - 1.0)


def _bad_log(wire_run, tmp_path, name, edit):
    lines = wire_run["log"].read_text().splitlines(keepends=True)
    path = tmp_path / name
    path.write_text(edit(lines))
    return path


def _header_with(lines, **changes):
    return json.dumps(dict(json.loads(lines[0]), **changes)) + "\n"


def _error_lines(result):
    """The CLI's error: one line of cause, one of fix, no traceback."""
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 2, result.stderr
    assert lines[0].startswith("dogzilla-gait: error: ") and lines[1].startswith("  fix: ")
    return lines


BAD_LOGS = {
    "schema": (lambda ls: _header_with(ls, schema_version=2) + "".join(ls[1:]), "schema version 2"),
    "kind": (
        lambda ls: _header_with(ls, kind="dogzilla-gait/servo-calibration") + "".join(ls[1:]),
        "not the header of a deploy --log",
    ),
    "truncated": (lambda ls: "".join(ls[:-1]) + ls[-1][: len(ls[-1]) // 2], "cut off mid-record"),
    "no ticks": (lambda ls: ls[0] + ls[-1], "has no ticks"),
    "no stand": (
        lambda ls: (
            json.dumps({k: v for k, v in json.loads(ls[0]).items() if k != "stand_t_s"})
            + "\n"
            + "".join(ls[1:])
        ),
        "the header has no stand_t_s",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_a_bad_log_is_one_line_with_a_fix_and_nothing_is_written(wire_run, tmp_path, case):
    edit, expected = BAD_LOGS[case]
    log = _bad_log(wire_run, tmp_path, f"{case}.jsonl", edit)
    out = tmp_path / "out"
    result = run_cli("compare", str(log), "--out", str(out), env=_env(wire_run["lock"]))
    assert result.returncode != 0
    cause, fix = _error_lines(result)
    assert expected in cause
    assert "--log" in fix or "delete" in fix  # a fix, not the command typed again
    assert not out.exists()


def test_a_calibration_with_an_unknown_key_is_refused_before_any_output(wire_run, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema_version": 1, "servos": {"shoulder": {"kq": 3.0}}}))
    out = tmp_path / "out"
    result = _compare(wire_run, out, "--calibration", str(bad))
    assert result.returncode != 0
    cause, _ = _error_lines(result)
    assert "kq" in cause
    assert not out.exists()


def _start_deploy(wire_run, port, log):
    """deploy --log into the emulator on ``port``, running in the background."""
    return subprocess.Popen(
        [sys.executable, "-m", "dogzilla_gait", *_deploy_args(wire_run["gait"], port, log)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO),
        env=_env(wire_run["lock"]),
    )  # fmt: skip


def test_a_log_cut_by_ctrl_c_ends_with_a_footer_that_says_so_and_compares(wire_run, tmp_path):
    log = tmp_path / "cut.jsonl"
    proc, port = start_emulator("--sim", env=_env(wire_run["lock"]))
    try:
        deploy = _start_deploy(wire_run, port, log)
        _when_logged(log, 20)
        deploy.send_signal(signal.SIGINT)
        _, err = deploy.communicate(timeout=30)
    finally:
        stop_process(proc)
    assert deploy.returncode == 128 + signal.SIGINT, err
    records = _records(log)  # every line whole
    ticks = [r for r in records if r["type"] == "tick"]
    assert 20 <= len(ticks) < N_SAMPLES
    end = records[-1]
    assert end["type"] == "end" and end["completed"] is False and "SIGINT" in end["reason"]
    assert end["stop_sent"] is True
    result = run_cli("compare", str(log), env=_env(wire_run["lock"]))
    assert result.returncode == 0, result.stderr
    assert "SIGINT" in result.stdout


def test_a_log_that_cannot_fit_the_period_is_refused_before_the_port(tmp_path):
    thesis = REPO / "configs" / "gaits" / "thesis.json"
    log = tmp_path / "run.jsonl"
    common = [str(thesis), "--dry-run", "--duration", "1", "--per-byte", "--log", str(log)]
    # one frame a byte with two heartbeat reads: the replay's tick alone is 26.50 ms;
    # + 8.47 ms of IMU = 34.97 ms
    refused = run_cli("deploy", *common, "--period", "0.030")
    assert refused.returncode != 0 and "--log needs 34.97 ms" in refused.stderr
    # at 36 ms the IMU fits, the servo read would take the tick over 90 %: not read
    fits = run_cli("deploy", *common, "--period", "0.036")
    assert fits.returncode == 0, fits.stderr
    assert "servo angles not read" in fits.stdout
    assert not log.exists()


def _when_logged(log, ticks):
    """Wait until the log holds this many ticks (a loop bound, not a time limit)."""
    for _ in range(600):
        if log.exists() and log.read_text().count('"type": "tick"') >= ticks:
            return
        time.sleep(0.05)


def test_a_log_cut_by_link_loss_says_so_in_its_footer(wire_run, tmp_path):
    log = tmp_path / "lost.jsonl"
    silent = tmp_path / "silent"
    proc, port = start_emulator("--silent-file", str(silent), env=_env(wire_run["lock"]))
    try:
        deploy = _start_deploy(wire_run, port, log)
        _when_logged(log, 10)
        silent.write_text("")  # the robot stops answering
        _, err = deploy.communicate(timeout=30)
    finally:
        stop_process(proc)
    assert deploy.returncode != 0 and "replay stopped early" in err
    records = _records(log)
    ticks = [r for r in records if r["type"] == "tick"]
    assert 10 <= len(ticks) < N_SAMPLES
    end = records[-1]
    assert end["type"] == "end" and end["completed"] is False
    assert "no reply" in end["reason"] and end["sent"] == len(ticks)


def test_a_replay_refused_before_its_first_sample_leaves_no_log(emulator, tmp_path):
    from dogzilla_gait.deploy.replay.log_budget import log_budget
    from dogzilla_gait.deploy.replay.plan import plan_replay
    from dogzilla_gait.deploy.replay.run_log import logged_replay
    from dogzilla_gait.deploy.wire.driver import Dogzilla
    from dogzilla_gait.deploy.wire.link_budget import tick_budget
    from dogzilla_gait.errors import SafetyError
    from dogzilla_gait.policies.gait import GaitParams

    plan = plan_replay(GaitParams(**WALKING), PERIOD_S, cycles=1)
    budget = log_budget(tick_budget(plan.frames()[0], PERIOD_S))
    log = tmp_path / "refused.jsonl"

    def refuse(driver, plan, **kwargs):
        raise SafetyError("the frames jump", "ramp")

    with Dogzilla(emulator.path, handle_signals=False) as dog:
        with pytest.raises(SafetyError):
            logged_replay(dog, plan, str(log), {"gait_file": "x"}, budget, refuse)
    assert not log.exists()
