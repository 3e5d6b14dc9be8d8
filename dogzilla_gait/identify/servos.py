"""Fit servo dynamics to the commands and read-backs of ``calibrate --stand | --floor``.

The MuJoCo model (base held in the air for ``--stand``: ``load_model(lifted=True)``; on
the floor for ``--floor``) replays each logged segment: from the angles read back just
before it, at rest, it is sent the logged commands at their logged send times, through
the servo model of :mod:`dogzilla_gait.envs.model` (native kp, kv, frictionloss,
armature; delay, slew limit and deadband on the ctrl path, :func:`~dogzilla_gait.envs.
model.servo_ctrl`'s pieces). The cost is the RMSE (rad) between the read-backs and the
simulated angles where the robot measured: at each read's time (the middle of its
request and reply) and rounded to the read-back's byte like the firmware rounds them.

CMA-ES (the ``cmaes`` package) searches the parameters in a box normalised to [0, 1]
(gains, friction, armature and speed limit on a log scale around the nominal servo; delay
and deadband linear), either one set shared by every joint or one per joint kind: one run
from the nominal servo and ``restarts - 1`` from random points (the cost has more than one
valley), each stopped when it stalls. All candidates of a generation are rolled out at
once (``mujoco.rollout`` over one model copy each, one thread). ``damping`` stays nominal:
a position servo's ``kv`` and the joint's damping act on the same joint velocity and
cannot be told apart. Armature carries a weak prior at the nominal value
(:func:`armature_prior`): the response fixes kp, kv and inertia only up to a common scale.

Every third segment is held out of the fit: ``rmse_before_rad`` (the nominal servo) and
``rmse_after_rad`` (the fit) are measured on those. The spread of each parameter is the
standard deviation over a bootstrap: fits restarted at the optimum on resampled segments.
"""

from __future__ import annotations

import copy
import datetime
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import mujoco
import numpy as np
from mujoco import rollout

from dogzilla_gait.deploy import protocol as P
from dogzilla_gait.deploy.servo_session import LOG_KIND, LOG_NAME, LOG_SCHEMA_VERSION, MODES
from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.errors import ArtifactError, ParameterError
from dogzilla_gait.identify.kinematics import log_path, servo_bytes_from_deg
from dogzilla_gait.identify.logs import log_records
from dogzilla_gait.policies.calibration import (
    DEFAULT_KINEMATICS,
    NOMINAL_SERVO,
    Calibration,
    Kinematics,
    ServoParams,
    Servos,
)
from dogzilla_gait.policies.kinematics import JOINT_NAMES, joint_to_servo, servo_to_joint

PathLike = Union[str, Path]
# Fitted parameters and their search box: (low, high, log scale). Gains, friction,
# armature and speed relative to the nominal servo; delay and deadband absolute.
FITTED = ("kp", "kv", "frictionloss", "armature", "delay_s", "deadband_rad", "max_speed_radps")
BOX = {
    "kp": (0.3, 3.0, True),
    "kv": (0.2, 5.0, True),
    "frictionloss": (0.05, 10.0, True),
    "armature": (0.1, 10.0, True),
    "delay_s": (0.0, 0.15, False),
    "deadband_rad": (0.0, 0.05, False),
    "max_speed_radps": (2.0, 40.0, True),
}
RELATIVE = ("kp", "kv", "frictionloss", "armature")  # box relative to the nominal value
SHARINGS = ("shared", "per-kind")
MIN_MOVE_BYTES = 4  # a joint kind whose read-backs span fewer bytes than this never moved
HELD_OUT_EVERY = 3  # segments 2, 5, 8, ... are held out of the fit
DEFAULT_GENERATIONS = 50  # per restart
DEFAULT_POPULATION = 10
DEFAULT_RESTARTS = 3
STALL_GENERATIONS = 10  # stop a run whose best improved less than STALL_TOL in this many
STALL_TOL = 0.002
ARMATURE_PRIOR_WEIGHT = 0.5
DEFAULT_BOOTSTRAP = 3
DEFAULT_SIGMA = 0.3
# The tests' short --stand session (16.4 s): steps of 0.1, 0.2 and 0.4 rad each way, 1 and
# 4 Hz sines and a 2 s chirp at 0.2 rad; plan_servos keywords.
SHORT_PLAN: Dict[str, Any] = {"frequencies_hz": (1.0, 4.0), "chirp_s": 2.0}


def _truth(kp: float, kv: float, delay_s: float, deadband_rad: float) -> Servos:
    p = ServoParams(kp=kp, kv=kv, delay_s=delay_s, deadband_rad=deadband_rad)
    return Servos(p, p, p)


# Hidden robots of ``dogzilla-gait bench servos``: weaker and laggier, stiffer and quicker.
BENCH_TRUTHS: Tuple[Tuple[str, Servos], ...] = (
    ("kp x0.7, kv x1.3, delay +25 ms, deadband 0.01", _truth(3.913, 0.0468, 0.065, 0.01)),
    ("kp x1.3, kv x0.8, delay -15 ms, deadband 0.004", _truth(7.267, 0.0288, 0.025, 0.004)),
)


# ---------------------------------------------------------------------------------------
# Logs
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Window:
    """One logged segment, as the replay needs it (angles in joint rad, actuator order).

    Attributes:
        source: the log file; segment: its index there; kind: step, sine or chirp.
        cmd_t: ``(m,)`` monotonic send times, s; cmd_q: ``(m, 12)`` commands.
        prior_q: ``(12,)`` the command in force before the segment.
        read_t: ``(r,)`` read times (middle of request and reply), s.
        read_q: ``(r, 12)`` read-backs (centre of their byte's bin).
        start_q: ``(12,)`` the read-back just before the segment (its initial state).
    """

    source: str
    segment: int
    kind: str
    cmd_t: np.ndarray
    cmd_q: np.ndarray
    prior_q: np.ndarray
    read_t: np.ndarray
    read_q: np.ndarray
    start_q: np.ndarray

    @property
    def t0(self) -> float:
        """Start of the replay: the segment's first command, s."""
        return float(self.cmd_t[0])


@dataclass
class ServoLogs:
    """The segments of one or more servo sessions of the same mode."""

    mode: str
    windows: List[Window]
    sources: Tuple[str, ...]
    firmware: Tuple[str, ...]
    motor_speed: Tuple[Any, ...] = ()


def _joint_rad(servo_deg: np.ndarray, kin: Kinematics) -> np.ndarray:
    """Servo deg ``(..., 4, 3)`` to joint rad ``(..., 12)`` in actuator order."""
    q = servo_to_joint(np.asarray(servo_deg, dtype=float), kin)
    return q.reshape(q.shape[:-2] + (consts.NUM_ACTUATORS,))


def quantise_rad(q_rad: np.ndarray, kin: Kinematics) -> np.ndarray:
    """Joint angles ``(..., 12)`` as the robot reports them: its servo angle rounded down
    to a MOTOR_ANGLE byte, read back as the centre of that byte's bin."""
    shape = q_rad.shape
    servo = joint_to_servo(q_rad.reshape(shape[:-1] + (consts.NUM_LEGS, 3)), kin)
    raw = servo_bytes_from_deg(servo)
    decoded = np.empty_like(servo)
    for j, scale in enumerate(P.MOTOR_SCALES):
        decoded[..., j] = scale.to_values(raw[..., j])
    return servo_to_joint(decoded, kin).reshape(shape)


def _records(log: Path) -> List[Dict[str, Any]]:
    """The records of a servo log, checked: header first, schema, kind, an end record."""
    records = []
    for number, where, record in log_records(log):
        if number == 1:
            if record.get("type") != "header" or record.get("schema_version") != LOG_SCHEMA_VERSION:
                raise ArtifactError(
                    f"{where}: not a calibration log of schema version {LOG_SCHEMA_VERSION}",
                    "record it again with this version of dogzilla-gait calibrate",
                )
            if record.get("kind") != LOG_KIND or record.get("mode") not in MODES:
                raise ArtifactError(
                    f"{where}: a {record.get('kind')!r} log, not a servo one",
                    "give the folders of calibrate --stand or --floor",
                )
        records.append(record)
    if not records or records[-1].get("type") != "end":
        raise ArtifactError(f"{log} is truncated (no end record)", "record the session again")
    return records


def _window(
    source: str,
    segment: int,
    kind: str,
    cmds: List[Tuple[float, np.ndarray]],
    reads: List[Tuple[float, np.ndarray]],
    prior: Optional[np.ndarray],
    before: Optional[np.ndarray],
) -> Optional[Window]:
    if not cmds or not reads or prior is None or before is None:
        return None
    return Window(
        source,
        segment,
        kind,
        np.array([c[0] for c in cmds]),
        np.array([c[1] for c in cmds]),
        prior,
        np.array([r[0] for r in reads]),
        np.array([r[1] for r in reads]),
        before,
    )


def load_servo_logs(paths: Sequence[PathLike], kin: Kinematics = DEFAULT_KINEMATICS) -> ServoLogs:
    """Read the segments of servo logs (folders calibrate wrote, or ``servos.jsonl`` files).

    Raises:
        ArtifactError: a missing, unfinished, truncated or wrong-schema log, a bad record,
            logs of both modes, read-backs that never move; one line naming the file.
    """
    windows: List[Window] = []
    sources, firmware, speeds, modes = [], [], [], set()
    for path in paths:
        log = log_path(path, LOG_NAME, "--stand or --floor")
        records = _records(log)
        head = records[0]
        modes.add(head["mode"])
        sources.append(str(log))
        firmware.append(str(head.get("firmware", "")))
        speeds.append(head.get("motor_speed"))
        kinds = [s.get("kind", "?") for s in head.get("plan", {}).get("segments", [])]
        current, cmds, reads = -1, [], []  # type: ignore[var-annotated]
        prior = before = None
        last_cmd = last_read = None
        for number, record in enumerate(records[1:-1], start=2):
            kind = record.get("type")
            if kind not in ("cmd", "read"):
                continue
            try:
                seg = int(record["seg"])
                deg = P.decode_motor_angles(bytes.fromhex(record["bytes"]))
                t = (
                    float(record["t_s"])
                    if kind == "cmd"
                    else 0.5 * (float(record["request_t_s"]) + float(record["reply_t_s"]))
                )
            except (KeyError, ValueError, TypeError):
                raise ArtifactError(
                    f"{log}:{number}: a {kind} record without its bytes or times",
                    "record the session again",
                ) from None
            q = _joint_rad(deg, kin)
            if seg != current:
                w = _window(str(log), current, _kind(kinds, current), cmds, reads, prior, before)
                if w is not None and current >= 0:
                    windows.append(w)
                current, cmds, reads = seg, [], []
                prior, before = last_cmd, last_read
            (cmds if kind == "cmd" else reads).append((t, q))
            if kind == "cmd":
                last_cmd = q
            else:
                last_read = q
        w = _window(str(log), current, _kind(kinds, current), cmds, reads, prior, before)
        if w is not None and current >= 0:
            windows.append(w)
    if len(modes) > 1:
        raise ArtifactError(
            f"the logs mix modes {sorted(modes)}", "fit --stand and --floor sessions separately"
        )
    if len(windows) < 2:
        raise ArtifactError(
            f"the logs hold {len(windows)} segment(s), the fit needs 2 or more",
            "run dogzilla-gait calibrate --stand (or --floor) with its default plan",
        )
    logs = ServoLogs(modes.pop(), windows, tuple(sources), tuple(firmware), tuple(speeds))
    check_moved(logs, kin)
    return logs


def _kind(kinds: Sequence[str], index: int) -> str:
    return kinds[index] if 0 <= index < len(kinds) else "?"


def check_moved(logs: ServoLogs, kin: Kinematics = DEFAULT_KINEMATICS) -> None:
    """Refuse logs where some joint kind's read-backs never moved (servos not following).

    Raises:
        ArtifactError: a joint kind whose read-backs span fewer than MIN_MOVE_BYTES bytes
            on every leg while its commands moved.
    """
    reads = np.concatenate([w.read_q for w in logs.windows])
    cmds = np.concatenate([w.cmd_q for w in logs.windows])

    def span_bytes(q: np.ndarray) -> np.ndarray:
        servo = joint_to_servo(q.reshape(-1, consts.NUM_LEGS, 3), kin)
        raw = servo_bytes_from_deg(servo)
        return (raw.max(axis=0) - raw.min(axis=0)).max(axis=0)  # (3,) best leg per kind

    read_span, cmd_span = span_bytes(reads), span_bytes(cmds)
    for j, name in enumerate(JOINT_NAMES):
        if cmd_span[j] >= MIN_MOVE_BYTES and read_span[j] < MIN_MOVE_BYTES:
            raise ArtifactError(
                f"the {name} read-backs never moved ({int(read_span[j])} byte steps) while "
                f"its commands spanned {int(cmd_span[j])}",
                "check that the servos are powered and the robot follows motor-angle writes, "
                "then record again",
            )


# ---------------------------------------------------------------------------------------
# Replay
# ---------------------------------------------------------------------------------------
def servo_overrides(servos: Servos) -> Dict[str, np.ndarray]:
    """Every servo parameter per actuator (``(12,)`` each)."""
    return {key: model_lib.servo_arrays(servos, key) for key in FITTED + ("damping",)}


class Replay:
    """The model that replays logged segments, for a batch of servo parameter sets.

    Args:
        mode: ``"stand"`` (base held in the air) or ``"floor"``.
        kinematics: the robot's geometry and servo zero (its model and its read-backs).
        batch: parameter sets rolled out at once.
    """

    def __init__(self, mode: str, kinematics: Kinematics, batch: int) -> None:
        self.kinematics = kinematics
        self.model = model_lib.load_model(
            calibration=Calibration(kinematics), lifted=mode == "stand"
        )
        self.ids = consts.lookup_ids(self.model)
        self.models = [copy.deepcopy(self.model) for _ in range(batch)]
        self.data = mujoco.MjData(self.model)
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
        columns = np.arange(n_act)[None, :]
        raw = np.empty((n_steps, n_b * n_act))
        for b, p in enumerate(params):
            # The command in force at each step: the latest that was sent delay_s before.
            latest = np.searchsorted(w.cmd_t, t[:, None] - p["delay_s"][None, :], "right") - 1
            held = w.cmd_q[np.maximum(latest, 0), columns]
            raw[:, b * n_act : (b + 1) * n_act] = np.where(latest >= 0, held, w.prior_q)
        speed = np.concatenate([p["max_speed_radps"] for p in params])
        band = np.concatenate([p["deadband_rad"] for p in params])
        initial = np.tile(w.prior_q, n_b)
        ctrl = model_lib.rate_limit_ctrl(raw, self.dt, speed, initial)
        ctrl = model_lib.deadband_ctrl(ctrl, band, initial)
        state0 = self._initial_state(w)
        states, _ = rollout.rollout(
            self.models[:n_b],
            self.data,
            initial_state=np.tile(state0, (n_b, 1)),
            control=ctrl.reshape(n_steps, n_b, n_act).transpose(1, 0, 2),
        )
        # states[:, k] is the state after step k, at time t0 + (k + 1) dt.
        k = np.clip(np.rint((w.read_t - w.t0) / self.dt).astype(int) - 1, 0, n_steps - 1)
        qpos = states[:, k, self.qpos_offset :]
        return qpos[:, :, self.ids.qpos_adr]


# ---------------------------------------------------------------------------------------
# Parameters <-> the search box
# ---------------------------------------------------------------------------------------
def _groups(sharing: str) -> List[Tuple[str, ...]]:
    """Joint kinds that share one parameter set."""
    return [JOINT_NAMES] if sharing == "shared" else [(name,) for name in JOINT_NAMES]


def _nominal_value(key: str) -> float:
    return float(getattr(NOMINAL_SERVO, key))


def to_unit(servos: Servos, sharing: str) -> np.ndarray:
    """A calibration's parameters as a point of the unit box (first kind of each group)."""
    out = []
    for group in _groups(sharing):
        params = getattr(servos, group[0])
        for key in FITTED:
            lo, hi, log = BOX[key]
            if key in RELATIVE:
                lo, hi = lo * _nominal_value(key), hi * _nominal_value(key)
            v = float(np.clip(getattr(params, key), lo, hi))
            out.append(np.log(v / lo) / np.log(hi / lo) if log else (v - lo) / (hi - lo))
    return np.array(out)


def from_unit(u: np.ndarray, sharing: str) -> Servos:
    """The servo section of a point of the unit box (damping nominal)."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    kinds: Dict[str, ServoParams] = {}
    for g, group in enumerate(_groups(sharing)):
        values = {}
        for i, key in enumerate(FITTED):
            lo, hi, log = BOX[key]
            if key in RELATIVE:
                lo, hi = lo * _nominal_value(key), hi * _nominal_value(key)
            x = float(u[g * len(FITTED) + i])
            values[key] = lo * (hi / lo) ** x if log else lo + x * (hi - lo)
        for name in group:
            kinds[name] = ServoParams(damping=NOMINAL_SERVO.damping, **values)
    return Servos(**kinds)


# ---------------------------------------------------------------------------------------
# Cost and the fit
# ---------------------------------------------------------------------------------------
def window_errors(
    replay: Replay, candidates: Sequence[Servos], windows: Sequence[Window]
) -> np.ndarray:
    """Sum of squared errors (rad²) and read count: ``(B, len(windows), 2)``."""
    params = [servo_overrides(c) for c in candidates]
    replay.set_candidates(params)
    out = np.zeros((len(candidates), len(windows), 2))
    for i, w in enumerate(windows):
        sim = quantise_rad(replay.simulate(params, w), replay.kinematics)
        err = sim - w.read_q[None]
        out[:, i, 0] = np.sum(err**2, axis=(1, 2))
        out[:, i, 1] = err[0].size
    return out


def rmse(errors: np.ndarray, weights: Optional[np.ndarray] = None) -> np.ndarray:
    """RMSE (rad) per candidate from :func:`window_errors` (windows weighted, e.g. a
    bootstrap's counts)."""
    w = np.ones(errors.shape[1]) if weights is None else np.asarray(weights, dtype=float)
    return np.sqrt((errors[..., 0] @ w) / (errors[..., 1] @ w))


def armature_prior(servos: Servos) -> float:
    """Factor on the cost for armature away from the nominal servo's (a log-normal prior).

    A servo's response sets kp, kv and the joint's inertia only up to a common scale (the
    linear dynamics depend on kp/I and kv/I); only gravity, friction and the torque
    limit, all weak on a stand, fix the scale. The rotor's inertia (armature) dominates
    the leg's, so without a prior the fit slides along that scale. The prior costs
    ARMATURE_PRIOR_WEIGHT per squared e-fold: a factor 2 costs 24 %, a factor 1.2 costs 1.7 %.
    """
    log_ratio = np.log(servos.per_joint("armature") / NOMINAL_SERVO.armature)
    return float(1.0 + ARMATURE_PRIOR_WEIGHT * np.mean(log_ratio**2))


def _cma(
    replay: Replay,
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    mean: np.ndarray,
    sigma: float,
    generations: int,
    population: int,
    seed: int,
) -> Tuple[np.ndarray, float, int]:
    """CMA-ES in the unit box; returns the best point, its cost and the evaluations.

    Stops early when the best cost has not improved by STALL_TOL in STALL_GENERATIONS.
    """
    from cmaes import CMA

    bounds = np.tile([0.0, 1.0], (len(mean), 1))
    optimizer = CMA(
        mean=np.clip(mean, 0.01, 0.99),
        sigma=sigma,
        bounds=bounds,
        seed=seed,
        population_size=population,
    )
    best, best_cost, evaluations = mean.copy(), np.inf, 0
    history: List[float] = []
    for _ in range(generations):
        points = [optimizer.ask() for _ in range(optimizer.population_size)]
        candidates = [from_unit(x, sharing) for x in points]
        errors = window_errors(replay, candidates, windows)
        costs = rmse(errors, weights) * np.array([armature_prior(c) for c in candidates])
        evaluations += len(points)
        optimizer.tell([(x, float(c)) for x, c in zip(points, costs)])
        i = int(np.argmin(costs))
        if costs[i] < best_cost:
            best, best_cost = points[i].copy(), float(costs[i])
        history.append(best_cost)
        stalled = (
            len(history) > STALL_GENERATIONS
            and history[-1] > (1 - STALL_TOL) * history[-1 - STALL_GENERATIONS]
        )
        if optimizer.should_stop() or stalled:
            break
    return best, best_cost, evaluations


def _restarts(
    replay: Replay,
    windows: Sequence[Window],
    sharing: str,
    start: np.ndarray,
    generations: int,
    population: int,
    restarts: int,
    seed: int,
) -> Tuple[np.ndarray, float, int]:
    """CMA-ES from the nominal servo and from ``restarts - 1`` random points of the box's
    middle; the best of all. The cost has a second valley (stiffer, more damped, faster
    servos) that one run from the nominal servo can settle in."""
    rng = np.random.default_rng(seed)
    ones = np.ones(len(windows))
    best, best_cost, evaluations = start, np.inf, 0
    for r in range(restarts):
        mean = start if r == 0 else rng.uniform(0.2, 0.8, len(start))
        point, cost, n = _cma(
            replay, windows, ones, sharing, mean, DEFAULT_SIGMA, generations, population, seed + r
        )
        evaluations += n
        if cost < best_cost:
            best, best_cost = point, cost
    return best, best_cost, evaluations


@dataclass
class ServoFit:
    """The result of :func:`fit_servos`."""

    servos: Servos
    sharing: str
    rmse_before_rad: float
    rmse_after_rad: float
    rmse_train_rad: float
    spread: Dict[str, Dict[str, Optional[float]]]
    held_out: List[int]
    fitted: List[int]
    evaluations: int
    generations: int
    population: int
    seed: int
    restarts: int = DEFAULT_RESTARTS
    extra: Dict[str, Any] = field(default_factory=dict)


def split(windows: Sequence[Window]) -> Tuple[List[int], List[int]]:
    """Indices of the fitted and the held-out windows (every HELD_OUT_EVERY-th held out)."""
    held = [i for i in range(len(windows)) if i % HELD_OUT_EVERY == HELD_OUT_EVERY - 1]
    if not held:
        held = [len(windows) - 1]
    return [i for i in range(len(windows)) if i not in held], held


def fit_servos(
    logs: ServoLogs,
    kinematics: Kinematics = DEFAULT_KINEMATICS,
    sharing: str = "shared",
    generations: int = DEFAULT_GENERATIONS,
    population: int = DEFAULT_POPULATION,
    bootstrap: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
    restarts: int = DEFAULT_RESTARTS,
) -> ServoFit:
    """CMA-ES over the servo parameters; held-out RMSE before and after; bootstrap spread.

    Raises:
        ParameterError: an unknown sharing, or a budget that is not positive.
    """
    if sharing not in SHARINGS:
        raise ParameterError(f"unknown sharing {sharing!r}", f"use one of {', '.join(SHARINGS)}")
    if generations < 1 or population < 4 or bootstrap < 0 or restarts < 1:
        raise ParameterError(
            f"generations {generations}, population {population}, bootstrap {bootstrap}, "
            f"restarts {restarts}",
            "give generations >= 1, population >= 4, bootstrap >= 0, restarts >= 1",
        )
    fitted, held = split(logs.windows)
    train = [logs.windows[i] for i in fitted]
    test = [logs.windows[i] for i in held]
    replay = Replay(logs.mode, kinematics, population)
    # The search starts at the nominal servo, its deadband just off the box's edge.
    off_edge = ServoParams(deadband_rad=0.0025)
    start = to_unit(Servos(off_edge, off_edge, off_edge), sharing)
    best, cost, evaluations = _restarts(
        replay, train, sharing, start, generations, population, restarts, seed
    )
    servos = from_unit(best, sharing)
    before_after = window_errors(replay, [Servos(), servos], test)
    rng = np.random.default_rng(seed)
    draws: List[Servos] = []
    for b in range(bootstrap):
        counts = np.bincount(rng.integers(0, len(train), len(train)), minlength=len(train))
        point, _, n = _cma(
            replay,
            train,
            counts.astype(float),
            sharing,
            best,
            DEFAULT_SIGMA / 4,
            max(3, generations // 5),
            population,
            seed + 1 + b,
        )
        evaluations += n
        draws.append(from_unit(point, sharing))
    # Sample standard deviation over the refits (none from fewer than two).
    spread: Dict[str, Dict[str, Optional[float]]] = {
        name: {
            key: float(np.std([getattr(getattr(d, name), key) for d in draws], ddof=1))
            if len(draws) >= 2
            else None
            for key in FITTED
        }
        for name in JOINT_NAMES
    }
    rmse_before, rmse_after = rmse(before_after)
    return ServoFit(
        servos,
        sharing,
        float(rmse_before),
        float(rmse_after),
        cost,
        spread,
        [logs.windows[i].segment for i in held],
        [logs.windows[i].segment for i in fitted],
        evaluations,
        generations,
        population,
        seed,
        restarts,
    )


def with_report(fit: ServoFit, logs: ServoLogs) -> Servos:
    """The fitted servo section with its provenance and held-out quality."""
    report = {
        "logs": list(logs.sources),
        "firmware": list(logs.firmware),
        "motor_speed": list(logs.motor_speed),
        "mode": logs.mode,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "method": "CMA-ES (cmaes) replaying the logged commands in MuJoCo",
        "parameters": fit.sharing,
        "fixed": {"damping": "nominal: a position servo's kv and the joint damping act alike"},
        "rmse_before_rad": fit.rmse_before_rad,
        "rmse_after_rad": fit.rmse_after_rad,
        "rmse_fitted_segments_rad": fit.rmse_train_rad,
        "held_out_segments": fit.held_out,
        "fitted_segments": fit.fitted,
        "spread": fit.spread,
        "evaluations": fit.evaluations,
        "generations": fit.generations,
        "restarts": fit.restarts,
        "population": fit.population,
        "seed": fit.seed,
    }
    s = fit.servos
    return Servos(s.shoulder, s.thigh, s.calf, fit=report)


def fit_table(fit: ServoFit) -> List[str]:
    """Lines for the user: each kind's parameters (± bootstrap spread) and the RMSE."""
    units = {
        "kp": "N·m/rad",
        "kv": "N·m·s/rad",
        "frictionloss": "N·m",
        "armature": "kg·m²",
        "delay_s": "s",
        "deadband_rad": "rad",
        "max_speed_radps": "rad/s",
    }
    lines = ["| parameter | nominal | " + " | ".join(JOINT_NAMES) + " |", "|---|---|---|---|---|"]
    for key in FITTED:
        cells = []
        for n in JOINT_NAMES:
            sd = fit.spread[n][key]
            value = f"{getattr(getattr(fit.servos, n), key):.4g}"
            cells.append(value if sd is None else f"{value} ± {sd:.2g}")
        lines.append(
            f"| {key} ({units[key]}) | {_nominal_value(key):.4g} | " + " | ".join(cells) + " |"
        )
    lines.append(
        f"held-out RMSE: nominal {fit.rmse_before_rad:.4f} rad -> fitted "
        f"{fit.rmse_after_rad:.4f} rad ({fit.rmse_before_rad / max(fit.rmse_after_rad, 1e-12):.1f}x"
        f" lower), {len(fit.held_out)} held-out / {len(fit.fitted)} fitted segments, "
        f"{fit.evaluations} rollouts"
    )
    return lines


# ---------------------------------------------------------------------------------------
# Simulated sessions (no wire): hidden truths for tests and the bench
# ---------------------------------------------------------------------------------------
SIM_SETTLE_S = 0.5  # the stand pose held before the plan, so the truth starts at rest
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
    :mod:`~dogzilla_gait.deploy.servo_session`.
    """
    rng = np.random.default_rng(seed)
    period = plan.command_period_s
    stand = np.tile(plan.stand_deg, (consts.NUM_LEGS, 1))
    n_settle = int(round(SIM_SETTLE_S / period))
    rows = np.concatenate([np.repeat(stand[None], n_settle, axis=0), plan.servo_deg])
    segs = np.concatenate([np.full(n_settle, -1), plan.segment])
    wire = [P.encode_motor_angles(r) for r in rows]
    cmd_t = np.arange(len(rows)) * period + rng.normal(0.0, jitter_s, len(rows))
    cmd_t = np.maximum.accumulate(cmd_t)
    read_t = np.arange(SIM_READ_PERIOD_S, cmd_t[-1] + period, SIM_READ_PERIOD_S)
    read_t = np.sort(read_t + rng.normal(0.0, jitter_s, len(read_t)))
    stand_q = _joint_rad(P.decode_motor_angles(wire[0]), kinematics)
    window = Window(
        "simulated",
        -1,
        "session",
        cmd_t,
        np.stack([_joint_rad(P.decode_motor_angles(w), kinematics) for w in wire]),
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
            "schema_version": LOG_SCHEMA_VERSION,
            "kind": LOG_KIND,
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
                    "bytes": P.encode_motor_angles(servo[k]).hex(),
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
