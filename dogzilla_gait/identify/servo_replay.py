"""Replaying logged servo commands in MuJoCo, for a batch of servo parameter sets.

The model (:func:`replay_model`: the base fixed in the air for ``--stand``; on the
floor for ``--floor``) is sent the logged commands at their logged send times through
the servo model of :mod:`dogzilla_gait.envs.model` (native kp, kv, damping,
frictionloss, armature; delay, slew limit and deadband on the ctrl path, the pieces of
:func:`~dogzilla_gait.envs.servo_ctrl.servo_ctrl`), and read where the robot measured: at
each read's time and rounded to the read-back's byte like the firmware rounds them.
A command acts from the moment it arrives (its send time plus the delay), not from the
next 2 ms physics step: each step's ctrl is the mean of the delayed commands over it
(:func:`~dogzilla_gait.envs.servo_ctrl.step_mean_ctrl`), so the replay does not depend on
where the simulator's grid falls between the logged times, and a change of the delay
moves it continuously.
"""

from __future__ import annotations

import copy
from typing import Dict, List, Optional, Sequence, Tuple

import mujoco
import numpy as np
from mujoco import rollout

from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs import servo_ctrl
from dogzilla_gait.identify.servo_logs import BIN_RAD, Window, quantise_rad
from dogzilla_gait.policies.calibration_data import SERVO_KEYS, Calibration, Kinematics, Servos


def servo_overrides(servos: Servos) -> Dict[str, np.ndarray]:
    """Every servo parameter per actuator (``(12,)`` each)."""
    return {key: model_lib.servo_arrays(servos, key) for key in SERVO_KEYS}


def replay_model(mode: str, kinematics: Kinematics) -> mujoco.MjModel:
    """The model a session is replayed in: the robot of ``kinematics``, its sensors off.

    On a stand (``mode == "stand"``) the base is fixed in the air at
    :data:`~dogzilla_gait.envs.model.LIFT_HEIGHT_M` with no free joint and no contacts:
    a stand is rigid and the hanging legs touch nothing, and without the weld's six
    constraint rows and the collision pass a step costs half. The replay reads joint
    angles only, so the sensors are not computed (that changes no state).
    """
    calibration = Calibration(kinematics)
    if mode == "stand":
        spec = model_lib.load_spec()
        model_lib.prepare_spec(spec, calibration)
        spec.delete(spec.joint(consts.ROOT_JOINT))
        spec.body(consts.ROOT_BODY).pos = [0.0, 0.0, model_lib.LIFT_HEIGHT_M]
        for key in spec.keys:  # the keyframes keep their joint part
            key.qpos, key.qvel = list(key.qpos)[7:], list(key.qvel)[6:]
        model = spec.compile()
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    else:
        model = model_lib.load_model(calibration=calibration)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
    return model


class Replay:
    """The model that replays logged segments, for a batch of servo parameter sets.

    Args:
        mode: ``"stand"`` (base held in the air) or ``"floor"``.
        kinematics: the robot's geometry and servo zero (its model and its read-backs).
        batch: parameter sets rolled out at once.
        threads: rollouts run in parallel (one ``MjData`` each); the results do not
            depend on it, nor on a candidate's place in the batch (a test checks).
        model: the model to replay in (default :func:`replay_model`).
    """

    def __init__(
        self,
        mode: str,
        kinematics: Kinematics,
        batch: int,
        threads: int = 1,
        model: Optional[mujoco.MjModel] = None,
    ) -> None:
        self.kinematics = kinematics
        self.model = replay_model(mode, kinematics) if model is None else model
        self.ids = consts.lookup_ids(self.model)
        self.models = [copy.deepcopy(self.model) for _ in range(batch)]
        self.data = mujoco.MjData(self.model)
        extra = max(1, min(int(threads), batch)) - 1
        self.datas = [self.data] + [mujoco.MjData(self.model) for _ in range(extra)]
        self.dt = float(self.model.opt.timestep)
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.qpos_offset = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME)
        self.batch = batch

    def _initial_state(self, w: Window) -> np.ndarray:
        model_lib.reset_to_home(self.model, self.data)
        self.data.qpos[self.ids.qpos_adr] = w.start_q
        self.data.qvel[:] = 0.0
        self.data.ctrl[self.ids.actuators] = w.prior_q
        mujoco.mj_forward(self.model, self.data)
        state = np.empty(mujoco.mj_stateSize(self.model, self.spec))
        mujoco.mj_getState(self.model, self.data, state, self.spec)
        return state

    def set_candidates(self, params: Sequence[Dict[str, np.ndarray]]) -> None:
        """Write each candidate's native servo terms into its model copy."""
        for b, p in enumerate(params):
            model_lib.set_servos(self.models[b], Servos(), overrides=p)

    def simulate(self, params: Sequence[Dict[str, np.ndarray]], w: Window) -> np.ndarray:
        """Simulated joint angles (rad, ``(B, r, 12)``) at the window's read times.

        Args:
            params: per candidate, every key of :data:`FITTED` and ``damping`` as a
                ``(12,)`` array (:func:`servo_overrides`), the ones last given to
                :meth:`set_candidates` (its native terms are the model copies').
            w: the segment.
        """
        n_b = len(params)
        if n_b > self.batch:
            raise ValueError(f"{n_b} parameter sets for a batch of {self.batch}")
        n_steps = int(np.ceil((w.read_t[-1] - w.t0) / self.dt)) + 1
        t = w.t0 + np.arange(n_steps) * self.dt
        n_act = consts.NUM_ACTUATORS
        raw = np.empty((n_steps, n_b * n_act))
        for b, p in enumerate(params):
            # Each step's mean of the commands sent delay_s before it (a command lands
            # inside a step, not on the simulator's grid).
            raw[:, b * n_act : (b + 1) * n_act] = servo_ctrl.step_mean_ctrl(
                w.cmd_t, w.cmd_q, w.prior_q, t, self.dt, p["delay_s"]
            )
        speed = np.concatenate([p["max_speed_radps"] for p in params])
        band = np.concatenate([p["deadband_rad"] for p in params])
        # The target the servo holds at the start: where it was read, as far as the
        # deadband lets it trail the command in force (a ramp into the stand pose leaves
        # it up to a deadband short; the command itself would pull the joint there).
        prior = np.tile(w.prior_q, n_b)
        initial = np.clip(np.tile(w.start_q, n_b), prior - band, prior + band)
        ctrl = servo_ctrl.rate_limit_ctrl(raw, self.dt, speed, initial)
        ctrl = servo_ctrl.deadband_ctrl(ctrl, band, initial)
        state0 = self._initial_state(w)
        states, _ = rollout.rollout(
            self.models[:n_b],
            self.datas if len(self.datas) > 1 else self.data,
            initial_state=np.tile(state0, (n_b, 1)),
            control=ctrl.reshape(n_steps, n_b, n_act).transpose(1, 0, 2),
        )
        # states[:, k] is the state after step k, at time t0 + (k + 1) dt; a read between
        # two steps sees the angle interpolated linearly between them (the robot's servo
        # does not move on the simulator's grid, and a fast joint moves 10 mrad in 1 ms).
        qpos = states[:, :, self.qpos_offset :][:, :, self.ids.qpos_adr]
        x = np.clip((w.read_t - w.t0) / self.dt - 1.0, 0.0, n_steps - 1.0)
        k = np.minimum(np.floor(x).astype(int), n_steps - 2)
        frac = (x - k)[None, :, None]
        return (1.0 - frac) * qpos[:, k] + frac * qpos[:, k + 1]


def join_sessions(windows: Sequence[Window]) -> List[Tuple[Window, List[int]]]:
    """Consecutive windows of the same log joined into one replay, with their indices.

    A session is replayed in one piece from its first segment's start: each segment
    then starts where the previous one left the joint (the friction band holds it up
    to frictionloss/kp off its target, a third of a thigh byte), not at a read-back
    rounded to its byte and at rest, an error of up to half a byte that a segment-wise
    replay carries through every hold.
    """
    out: List[Tuple[Window, List[int]]] = []
    start = 0
    for i in range(1, len(windows) + 1):
        if i < len(windows) and windows[i].source == windows[start].source:
            continue
        group = windows[start:i]
        first = group[0]
        joined = Window(
            first.source,
            first.segment,
            "session",
            np.concatenate([w.cmd_t for w in group]),
            np.concatenate([w.cmd_q for w in group]),
            first.prior_q,
            np.concatenate([w.read_t for w in group]),
            np.concatenate([w.read_q for w in group]),
            first.start_q,
        )
        out.append((joined, list(range(start, i))))
        start = i
    return out


def replay_windows(
    replay: Replay,
    params: Sequence[Dict[str, np.ndarray]],
    windows: Sequence[Window],
    rounded: bool = True,
) -> List[np.ndarray]:
    """Simulated read-backs of each window, ``(B, r, 12)``, rounded to their byte (the
    simulated angles themselves with ``rounded=False``).

    ``windows`` are whole sessions (a log's segments in order, or a prefix of them):
    each session is replayed in one piece (:func:`join_sessions`) and split by segment.
    ``params`` are the ones last given to :meth:`Replay.set_candidates`.
    """
    out: List[np.ndarray] = [np.empty(0)] * len(windows)
    for whole, indices in join_sessions(windows):
        sim = replay.simulate(params, whole)
        if rounded:
            sim = quantise_rad(sim, replay.kinematics)
        stops = np.cumsum([len(windows[i].read_t) for i in indices])
        for i, part in zip(indices, np.split(sim, stops[:-1], axis=1)):
            out[i] = part
    return out


def window_errors(
    replay: Replay, candidates: Sequence[Servos], windows: Sequence[Window]
) -> np.ndarray:
    """Sum of squared errors (rad²) and read count: ``(B, len(windows), 2)``, the windows
    replayed as :func:`replay_windows` does (rounded to the read-back's byte)."""
    params = [servo_overrides(c) for c in candidates]
    replay.set_candidates(params)
    out = np.zeros((len(candidates), len(windows), 2))
    for i, (w, sim) in enumerate(zip(windows, replay_windows(replay, params, windows))):
        err = sim - w.read_q[None]
        out[:, i, 0] = np.sum(err**2, axis=(1, 2))
        out[:, i, 1] = err[0].size
    return out


def outside_bin_residuals(
    replay: Replay,
    candidates: Sequence[Servos],
    windows: Sequence[Window],
    weights: np.ndarray,
) -> np.ndarray:
    """How far each simulated angle lies outside its read-back's byte bin (rad, signed;
    0 inside), over the windows of positive weight, times the square root of the weight:
    ``(B, n)``, one row per candidate.

    A read-back says the angle was somewhere in its byte's bin: the residual of a
    simulated angle is its distance from that bin. Unlike the rounded angle of
    :func:`window_errors` it moves continuously with the parameters, so a local least
    squares can follow it; the truth of a session that its model replays exactly scores
    0 but for the reads' timing.
    """
    params = [servo_overrides(c) for c in candidates]
    replay.set_candidates(params)
    out: List[np.ndarray] = []
    for i, part in enumerate(replay_windows(replay, params, windows, rounded=False)):
        if weights[i] <= 0:
            continue
        d = part - windows[i].read_q[None]
        r = np.sign(d) * np.maximum(np.abs(d) - 0.5 * BIN_RAD, 0.0)
        out.append(np.sqrt(weights[i]) * r.reshape(len(candidates), -1))
    return np.concatenate(out, axis=1)


def rmse(errors: np.ndarray, weights: Optional[np.ndarray] = None) -> np.ndarray:
    """RMSE (rad) per candidate from :func:`window_errors` (windows weighted, e.g. a
    bootstrap's counts)."""
    w = np.ones(errors.shape[1]) if weights is None else np.asarray(weights, dtype=float)
    return np.sqrt((errors[..., 0] @ w) / (errors[..., 1] @ w))
