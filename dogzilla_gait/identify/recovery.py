"""The recovery benches' parts (``bench kinematics``, ``bench servos``): calibrate's sessions
run through a pty emulator of a robot whose calibration is a hidden truth, and what a
recovered servo must meet.

The emulator's MuJoCo body is handed to it here, as ``emulate --sim`` does; the emulator
itself imports no simulator.
"""

from __future__ import annotations

from typing import Any, Dict, Tuple

# What a recovered servo must meet, per session mode: delay error (s), kp and kv + damping
# relative error, held-out RMSE cut. On the floor the body loads the legs and the steps
# are smaller, so the bounds are looser.
SERVO_TOLERANCES: Dict[str, Tuple[float, float, float]] = {
    "stand": (0.008, 0.15, 3.0),
    "floor": (0.015, 0.30, 2.0),
}


def servo_criterion(mode: str) -> str:
    """The requirement a recovered servo meets in ``mode``, in words (SERVO_TOLERANCES)."""
    delay_s, gain, cut = SERVO_TOLERANCES[mode]
    return (
        f"{mode}: delay within {1000 * delay_s:g} ms, kp and kv + damping within "
        f"{100 * gain:g} %, held-out RMSE cut at least {cut:g}x"
    )


def servo_row(name: str, seed: int, truth: Any, fit: Any, mode: str) -> Dict[str, Any]:
    """One bench case: the thigh's truth, fit and errors, and whether it meets the
    requirement of ``mode`` (:func:`servo_criterion`) on every joint kind's delay."""
    from dogzilla_gait.identify.servos import gain_errors

    delay_tol_s, gain_tol, cut_min = SERVO_TOLERANCES[mode]
    t, f = truth.thigh, fit.servos.thigh
    err = gain_errors(f, t)
    delay_err = max(abs(k.delay_s - t.delay_s) for k in fit.servos.kinds())
    cut = fit.rmse_before_rad / max(fit.rmse_after_rad, 1e-12)
    return {
        "truth": name,
        "seed": seed,
        "kp": [t.kp, f.kp, err["kp"]],
        "kv": [t.kv, f.kv, err["kv"]],
        "kv_plus_damping_err": err["kv+damping"],
        "armature": [t.armature, f.armature, f.armature / t.armature - 1.0],
        "delay_s": [t.delay_s, f.delay_s, delay_err],
        "deadband_rad": [t.deadband_rad, f.deadband_rad],
        "rmse_before_rad": fit.rmse_before_rad,
        "rmse_after_rad": fit.rmse_after_rad,
        "passed": bool(
            delay_err <= delay_tol_s
            and max(abs(err["kp"]), abs(err["kv+damping"])) <= gain_tol
            and cut >= cut_min
        ),
    }


def kinematic_session_pairs(truth: Any, plan: Any, sim: bool) -> Any:
    """Run calibrate's session on a pty emulator of ``truth``; the pairs of its log."""
    import io
    import tempfile
    from pathlib import Path

    from dogzilla_gait.deploy.calibration import kinematic_session as session
    from dogzilla_gait.deploy.log_schemas import KINEMATICS_LOG
    from dogzilla_gait.identify.kinematics import load_kinematic_logs
    from dogzilla_gait.policies.calibration_data import Calibration

    header = {"type": "header", "schema_version": KINEMATICS_LOG.version,
              "kind": KINEMATICS_LOG.kind}  # fmt: skip
    with tempfile.TemporaryDirectory() as folder:
        buffer = io.StringIO()
        on_emulator(Calibration(truth), sim, session.run_kinematics, plan, buffer, header)
        (Path(folder) / KINEMATICS_LOG.file_name).write_text(buffer.getvalue())
        return load_kinematic_logs([folder])


def servo_session_log(truth: Any, plan: Any, folder: Any) -> None:
    """Run calibrate's servo session (``plan.mode``: stand lifted, floor standing) on a pty
    emulator whose servos are ``truth``."""
    from dogzilla_gait.deploy.calibration import servo_session as session
    from dogzilla_gait.deploy.log_schemas import SERVO_LOG
    from dogzilla_gait.policies.calibration_data import Calibration

    header = {"type": "header", "schema_version": SERVO_LOG.version,
              "kind": SERVO_LOG.kind, "mode": plan.mode, "plan": plan.describe()}  # fmt: skip
    with open(folder / SERVO_LOG.file_name, "w", encoding="utf-8") as log:
        on_emulator(Calibration(servos=truth), True, session.run_servos, plan, log, header,
                     lifted=plan.mode == "stand")  # fmt: skip


def on_emulator(
    truth: Any, sim: bool, run: Any, plan: Any, log: Any, header: Any, lifted: bool = True
) -> None:
    """Run one of calibrate's sessions (``run``) through a pty emulator of a robot (lifted,
    or standing on the floor) whose calibration is ``truth``: its MuJoCo body (handed in, as
    ``emulate --sim`` does) or, without ``sim``, its firmware kinematics alone."""
    from dogzilla_gait.deploy.wire.driver import Dogzilla
    from dogzilla_gait.emulator.pty_emulator import PtyEmulator
    from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla, make_body
    from dogzilla_gait.envs.emulated_body import SimBody

    body = make_body("sim" if sim else "kinematic", truth, lifted=lifted, sim_body=SimBody)
    with PtyEmulator(VirtualDogzilla(body)) as emu, Dogzilla(emu.path) as dog:
        run(dog, plan, log, header)
