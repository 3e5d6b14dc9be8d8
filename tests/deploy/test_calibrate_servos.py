"""``calibrate --stand`` through the wire into a robot whose servos are hidden, and ``fit``.

The emulated robot's servos differ from the nominal model (``emulate --sim --lifted
--calibration TRUTH.json``); only the serial link tells the client about them. The
emulator's body steps the same servo model the fit replays, so a recovery here checks
self-consistency through the wire (those tests are named so, in the slow tier).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_deploy_cli import run_cli, start_emulator, stop_process

from dogzilla_gait.deploy.calibration.servo_session import MODE_CAP_RAD, plan_servos
from dogzilla_gait.deploy.wire import bytemaps, registers
from dogzilla_gait.deploy.wire.firmware import STAND_SERVO_DEG
from dogzilla_gait.errors import ParameterError
from dogzilla_gait.identify.servo_logs import load_servo_logs
from dogzilla_gait.identify.servo_sim import SHORT_PLAN
from dogzilla_gait.identify.servos import gain_errors
from dogzilla_gait.policies.calibration import load_calibration
from dogzilla_gait.policies.calibration_data import DEFAULT_KINEMATICS, ServoParams
from dogzilla_gait.policies.kinematics import MOTOR_LIMIT_DEG, servo_to_joint

# kp x0.7, kv x1.3, delay +25 ms (nominal 40 ms), deadband 0.01 rad.
HIDDEN = {"kp": 3.913, "kv": 0.0468, "delay_s": 0.065, "deadband_rad": 0.01}
HIDDEN_SERVO = ServoParams(**HIDDEN)  # damping, friction and armature nominal
TRUTH = {"schema_version": 1, "servos": {k: dict(HIDDEN) for k in ("shoulder", "thigh", "calf")}}
SHORT = ["--frequencies", "1", "4", "--chirp", "2"]
assert SHORT_PLAN == {"frequencies_hz": (1.0, 4.0), "chirp_s": 2.0}
FLOOR_KP_REL = 0.3
FLOOR_DELAY_S = 0.015
FLOOR_RMSE_CUT = 2.0


@pytest.mark.parametrize("mode", ["stand", "floor"])
def test_plan_stays_inside_motor_limit_and_the_mode_cap_both_ways(mode):
    plan = plan_servos(mode, STAND_SERVO_DEG)
    lo, hi = MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1]
    assert np.all(plan.servo_deg >= lo + 2.0 - 1e-9) and np.all(plan.servo_deg <= hi - 2.0 + 1e-9)
    swing = plan.servo_deg - STAND_SERVO_DEG
    cap_deg = np.degrees(MODE_CAP_RAD[mode])
    assert np.abs(swing).max() <= cap_deg + 1e-9
    # Every joint of every leg goes both ways by most of the cap, and every segment
    # starts and ends at the stand pose.
    assert np.all(swing.max(axis=0) > 0.9 * cap_deg) and np.all(swing.min(axis=0) < -0.9 * cap_deg)
    for seg in plan.segments:
        np.testing.assert_allclose(swing[seg.start], 0.0, atol=1e-9)
        np.testing.assert_allclose(swing[seg.stop - 1], 0.0, atol=1e-9)


def test_plan_refuses_amplitudes_above_the_mode_cap():
    with pytest.raises(ParameterError, match="cap"):
        plan_servos("floor", STAND_SERVO_DEG, amplitudes_rad=(0.2,))


def test_dry_run_prints_the_plan_and_its_duration_without_a_port():
    result = run_cli("calibrate", "--stand", "--dry-run", *SHORT)
    assert result.returncode == 0, result.stderr
    # Three amplitudes up and down (6 steps of 0.3 + 0.5 + 0.5 + 0.3 s), sines of 2 s
    # (two cycles at 1 Hz) and 1 s (at least a second at 4 Hz), a 2 s chirp, each framed
    # by 0.3 s holds: 9.6 + 2.6 + 1.6 + 2.6 s.
    assert "16.4 s" in result.stdout and "nothing sent, port not opened" in result.stdout
    assert sum(line.startswith("segment ") for line in result.stdout.splitlines()) == 9


def test_a_plan_outside_the_cap_sends_no_motion_frame(tmp_path, emulator):
    out = tmp_path / "log"
    result = run_cli("calibrate", "--floor", "--yes", "--port", emulator.path, "--out", str(out),
                     "--amplitudes", "0.3")  # fmt: skip
    assert result.returncode != 0
    assert len(result.stderr.strip().splitlines()) == 2  # cause and fix
    assert not out.exists()
    assert emulator.writes(registers.MOTOR_ANGLE) == [] and emulator.received == []


def wire_session(tmp_path, mode):
    """``calibrate --MODE`` (the short plan) through the wire into an emulator whose servos
    are the hidden ones: lifted for stand, on the floor for floor. The log folder."""
    truth = tmp_path / "TRUTH.json"
    truth.write_text(json.dumps(TRUTH))
    where = ("--lifted",) if mode == "stand" else ()
    proc, port = start_emulator("--sim", *where, "--calibration", str(truth))
    log = tmp_path / "session"
    try:
        result = run_cli("calibrate", f"--{mode}", "--yes", "--port", port, "--out", str(log),
                         *SHORT, timeout=120)  # fmt: skip
    finally:
        stop_process(proc)
    assert result.returncode == 0, result.stderr
    return log


def fit_cli(log, out, *args, timeout=1500):
    result = run_cli("fit", str(log), "--out", str(out), *args, timeout=timeout)
    assert result.returncode == 0, result.stderr
    # While it runs the fit shows its stage, generation and best cost on stderr.
    progress = [line for line in result.stderr.splitlines() if "generation" in line]
    assert progress and all(" s] CMA-ES" in p or " s] bootstrap" in p for p in progress)
    assert all("best RMSE" in p and "mrad" in p for p in progress)
    return load_calibration(out).servos


@pytest.mark.realtime
def test_stand_session_through_the_wire_logs_reads_and_a_tiny_fit_lowers_held_out_rmse(tmp_path):
    log = wire_session(tmp_path, "stand")
    records = [json.loads(line) for line in (log / "servos.jsonl").read_text().splitlines()]
    head = records[0]
    assert head["kind"] == "servos" and head["mode"] == "stand" and head["motor_speed"] == 255
    assert head["firmware"] == "EMU-0.1" and head["battery_pct"] == 80
    reads = [r for r in records if r["type"] == "read"]
    cmds = [r for r in records if r["type"] == "cmd"]
    assert len(reads) > 3 * len(cmds)  # read back between writes, as fast as the link allows
    assert all(r["request_t_s"] < r["reply_t_s"] for r in reads)

    # A fit far too short to recover the servo still finds one nearer the hidden servo
    # than the nominal model on the segments it never saw, and writes file and report.
    out, report = tmp_path / "calibration.json", tmp_path / "report"
    servos = fit_cli(log, out, "--report", str(report), "--generations", "2",
                     "--restarts", "1", "--population", "4", "--bootstrap", "0",
                     "--no-polish")  # fmt: skip
    fit = servos.fit
    assert fit["rmse_after_rad"] < fit["rmse_before_rad"]
    assert fit["logs"] == [str(log / "servos.jsonl")] and fit["mode"] == "stand"
    held, fitted = set(fit["held_out_segments"]), set(fit["fitted_segments"])
    assert held and fitted and held.isdisjoint(fitted)
    for name in ("shoulder", "thigh", "calf"):
        png = report / f"servo_{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((report / "fit.json").read_text())["rmse_after_rad"] == fit["rmse_after_rad"]


@pytest.mark.realtime
def test_floor_session_through_the_wire_is_read_back_by_the_log_reader(tmp_path):
    log = wire_session(tmp_path, "floor")
    logs = load_servo_logs([log])
    plan = plan_servos("floor", STAND_SERVO_DEG, **SHORT_PLAN)
    assert logs.mode == "floor" and logs.firmware == ("EMU-0.1",)
    assert [w.segment for w in logs.windows] == list(range(len(plan.segments)))
    # Every segment's read-backs lie inside its commands' span, as often as the link
    # allows (a read takes 1.3 ms of the 115200-baud line, a command period 20 ms).
    for w in logs.windows:
        assert w.read_t[0] >= w.cmd_t[0] - 0.05 and len(w.read_t) > len(w.cmd_t)
    # The commands the reader gives the fit are the plan's rows as the wire carried them
    # (bytes), in joint radians through the default geometry, every row in order.
    for w in logs.windows:
        rows = plan.servo_deg[plan.segment == w.segment]
        sent = np.array(
            [bytemaps.decode_motor_angles(bytemaps.encode_motor_angles(r)) for r in rows]
        )
        joint = servo_to_joint(sent, DEFAULT_KINEMATICS).reshape(len(rows), -1)
        np.testing.assert_allclose(w.cmd_q, joint, atol=1e-9)


@pytest.mark.slow
def test_self_consistency_stand_session_through_the_wire_then_fit_recovers_the_servos(tmp_path):
    log = wire_session(tmp_path, "stand")
    servos = fit_cli(log, tmp_path / "calibration.json", "--bootstrap", "2", "--restarts", "2")
    fit = servos.fit
    assert fit["rmse_before_rad"] >= 3.0 * fit["rmse_after_rad"]
    assert set(fit["spread"]) == {"shoulder", "thigh", "calf"}
    errors = gain_errors(servos.thigh, HIDDEN_SERVO)  # kv + damping: one term
    delay_err_s = max(
        abs(k.delay_s - HIDDEN["delay_s"]) for k in (servos.shoulder, servos.thigh, servos.calf)
    )
    # The requirement: delay within 8 ms, kp and kv + damping within 15 %.
    assert delay_err_s <= 0.008, f"delay {1000 * delay_err_s:.1f} ms off; {errors}"
    assert max(abs(errors["kp"]), abs(errors["kv+damping"])) <= 0.15, errors


@pytest.mark.slow
def test_self_consistency_floor_session_through_the_wire_then_fit_with_the_free_base(tmp_path):
    # The robot stands on the floor (not lifted): small steps and sines, the legs loaded
    # by the body, its base free in the replay. The bounds are looser than lifted:
    # FLOOR_KP_REL on kp and kv, FLOOR_DELAY_S on the delay, a FLOOR_RMSE_CUT cut.
    log = wire_session(tmp_path, "floor")
    servos = fit_cli(log, tmp_path / "calibration.json", "--bootstrap", "0")
    assert servos.fit["mode"] == "floor"
    assert servos.fit["rmse_before_rad"] >= FLOOR_RMSE_CUT * servos.fit["rmse_after_rad"]
    for kind in (servos.shoulder, servos.thigh, servos.calf):
        assert abs(kind.delay_s - HIDDEN["delay_s"]) <= FLOOR_DELAY_S
    errors = gain_errors(servos.thigh, HIDDEN_SERVO)
    assert max(abs(errors["kp"]), abs(errors["kv+damping"])) <= FLOOR_KP_REL, errors
