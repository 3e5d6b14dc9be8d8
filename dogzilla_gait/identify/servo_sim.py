"""Simulated servo sessions (no wire): the logs a hidden robot would give.

For the tests and ``dogzilla-gait bench servos``: a robot whose servos are ``truth``
runs a plan of :func:`~dogzilla_gait.deploy.calibration.servo_session.plan_servos`; its log has the
records ``calibrate`` writes, the read-backs rounded to their byte and every time
shifted by jitter.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Tuple, Union

import numpy as np

from dogzilla_gait.deploy.log_schemas import SERVO_LOG, SERVO_SETTLE_S
from dogzilla_gait.deploy.wire import bytemaps
from dogzilla_gait.envs import constants as consts
from dogzilla_gait.identify.servo_logs import Window, _joint_rad
from dogzilla_gait.identify.servo_replay import Replay, servo_overrides
from dogzilla_gait.policies.calibration_data import (
    DEFAULT_KINEMATICS,
    Kinematics,
    ServoParams,
    Servos,
)
from dogzilla_gait.policies.kinematics import joint_to_servo

PathLike = Union[str, Path]
# The tests' short --stand session (16.4 s): steps of 0.1, 0.2 and 0.4 rad each way, 1 and
# 4 Hz sines and a 2 s chirp at 0.2 rad; plan_servos keywords.
SHORT_PLAN: Dict[str, Any] = {"frequencies_hz": (1.0, 4.0), "chirp_s": 2.0}


def _truth(kp: float, kv: float, delay_s: float, deadband_rad: float, **other: float) -> Servos:
    p = ServoParams(kp=kp, kv=kv, delay_s=delay_s, deadband_rad=deadband_rad, **other)
    return Servos(p, p, p)


# Hidden robots of ``dogzilla-gait bench servos`` and the tests: weaker and laggier,
# stiffer and quicker, and one whose rotor inertia and friction are not the nominal ones
# (the fit has no prior that would pull them there).
BENCH_TRUTHS: Tuple[Tuple[str, Servos], ...] = (
    ("kp x0.7, kv x1.3, delay +25 ms, deadband 0.01", _truth(3.913, 0.0468, 0.065, 0.01)),
    ("kp x1.3, kv x0.8, delay -15 ms, deadband 0.004", _truth(7.267, 0.0288, 0.025, 0.004)),
    (
        "kp x0.86, kv x0.83, armature x1.5, friction x1.74, delay +10 ms, deadband 0.006",
        _truth(4.8, 0.03, 0.05, 0.006, armature=0.00084, frictionloss=0.03),
    ),
)


SIM_READ_PERIOD_S = 0.003  # a read-back about every 3 ms, like the pty link
SIM_READ_S = 0.0012  # request to reply


def simulate_session(
    truth: Servos,
    plan: Any,
    path: PathLike,
    kinematics: Kinematics = DEFAULT_KINEMATICS,
    jitter_s: float = 0.0005,
    seed: int = 0,
) -> Path:
    """Write the log a robot with servos ``truth`` would give for ``plan`` (no link).

    Commands on the plan's schedule, read-backs about every SIM_READ_PERIOD_S, every
    time shifted by Gaussian jitter of ``jitter_s``; the truth replayed by
    :class:`Replay` and rounded to the read-back bytes, in the records of
    :mod:`~dogzilla_gait.deploy.calibration.servo_session`.
    """
    rng = np.random.default_rng(seed)
    period = plan.command_period_s
    stand = np.tile(plan.stand_deg, (consts.NUM_LEGS, 1))
    n_settle = int(round(SERVO_SETTLE_S / period))  # calibrate's hold before the plan
    rows = np.concatenate([np.repeat(stand[None], n_settle, axis=0), plan.servo_deg])
    segs = np.concatenate([np.full(n_settle, -1), plan.segment])
    wire = [bytemaps.encode_motor_angles(r) for r in rows]
    cmd_t = np.arange(len(rows)) * period + rng.normal(0.0, jitter_s, len(rows))
    cmd_t = np.maximum.accumulate(cmd_t)
    read_t = np.arange(SIM_READ_PERIOD_S, cmd_t[-1] + period, SIM_READ_PERIOD_S)
    read_t = np.sort(read_t + rng.normal(0.0, jitter_s, len(read_t)))
    stand_q = _joint_rad(bytemaps.decode_motor_angles(wire[0]), kinematics)
    window = Window(
        "simulated",
        -1,
        "session",
        cmd_t,
        np.stack([_joint_rad(bytemaps.decode_motor_angles(w), kinematics) for w in wire]),
        stand_q,
        read_t,
        np.zeros((len(read_t), consts.NUM_ACTUATORS)),
        stand_q,
    )
    replay = Replay(plan.mode, kinematics, 1)
    params = [servo_overrides(truth)]
    replay.set_candidates(params)
    q = replay.simulate(params, window)[0]
    servo = joint_to_servo(q.reshape(-1, consts.NUM_LEGS, 3), kinematics)
    records: List[Dict[str, Any]] = [
        {
            "type": "header",
            "schema_version": SERVO_LOG.version,
            "kind": SERVO_LOG.kind,
            "mode": plan.mode,
            "plan": plan.describe(),
            "firmware": "simulated",
            "motor_speed": None,
        }
    ]
    seg_of_read = segs[np.clip(np.searchsorted(cmd_t, read_t, "right") - 1, 0, len(segs) - 1)]
    events = [(t, 0, k) for k, t in enumerate(cmd_t)] + [(t, 1, k) for k, t in enumerate(read_t)]
    for t, is_read, k in sorted(events):
        if is_read:
            records.append(
                {
                    "type": "read",
                    "seg": int(seg_of_read[k]),
                    "bytes": bytemaps.encode_motor_angles(servo[k]).hex(),
                    "request_t_s": float(t - SIM_READ_S / 2),
                    "reply_t_s": float(t + SIM_READ_S / 2),
                }
            )
        else:
            records.append(
                {"type": "cmd", "seg": int(segs[k]), "bytes": wire[k].hex(), "t_s": float(t)}
            )
    records.append({"type": "end", "completed": True})
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    return out
