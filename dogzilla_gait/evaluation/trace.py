"""What one evaluated episode did, step by step: the data behind the report's plots and video.

:class:`TraceRecorder` stands in for the env in
:func:`~dogzilla_gait.envs.evaluate.evaluate_params`: it passes every call through, and
for the first episode of the evaluation it keeps, per physics step, the base pose, the
measured feet in the vendor leg frame, the contacts and the stability margin next to what
the step function planned, and per cycle the parameters and the cycle's speed and margin.
Frames the env rendered are handed to a callback cycle by cycle, so a long episode never
holds its whole video in memory.

The measurement math is pure functions, vectorised over steps and legs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from dogzilla_gait.policies.gait import GaitParams, leg_frame_targets
from dogzilla_gait.policies.kinematics import body_to_leg_frame


# ---------------------------------------------------------------------------------------
# Pure functions
# ---------------------------------------------------------------------------------------
def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` in (w, x, y, z).

    The matrix maps body-frame vectors to the world frame (MuJoCo's ``xmat``).
    """
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def feet_in_leg_frame(
    feet_world_m: np.ndarray, base_pos_m: np.ndarray, base_quat: np.ndarray
) -> np.ndarray:
    """Measured feet relative to the body, in the vendor leg frame (mm, z down).

    ``p_body = Rᵀ (p_world - base)`` with the base pose of the free joint (whose frame is
    the body frame of :mod:`~dogzilla_gait.policies.kinematics`), then each leg's
    :func:`~dogzilla_gait.policies.kinematics.body_to_leg_frame`.

    Args:
        feet_world_m: foot sites, world frame, ``(n, 4, 3)`` m, LEGS order.
        base_pos_m: base position, ``(n, 3)`` m.
        base_quat: base orientation, ``(n, 4)`` (w, x, y, z).

    Returns:
        ``(n, 4, 3)`` mm in each leg's frame, directly comparable with
        :func:`~dogzilla_gait.policies.gait.leg_frame_targets`.
    """
    rot = quat_to_matrix(base_quat)
    rel = np.asarray(feet_world_m, dtype=float) - np.asarray(base_pos_m, dtype=float)[:, None, :]
    body = np.einsum("nji,nkj->nki", rot, rel)  # Rᵀ · rel for every step and foot
    return body_to_leg_frame(body)


def planned_leg_targets(
    params: GaitParams, n_steps: int, dt_s: float, control_period_s: float
) -> Tuple[np.ndarray, np.ndarray]:
    """The step function's foot targets at every physics step of one cycle, as sent.

    The env holds each target for ``control_period_s`` (zero-order hold), so the targets
    are the step function (thesis eqs. 29-31) at the held times.

    Returns:
        ``(feet_mm, support)``: ``(n, 4, 3)`` leg frame mm and ``(n, 4)`` planned support.
    """
    t = np.arange(n_steps) * dt_s
    held = np.floor(t / control_period_s + 1e-9) * control_period_s
    return leg_frame_targets(params, held)


def trailing_mean(values: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Mean of ``values[i - window[i] + 1 : i + 1]`` for every i (shorter at the start).

    Args:
        values: ``(n,)`` samples.
        window: ``(n,)`` window lengths in samples (>= 1), may change along the array.
    """
    v = np.asarray(values, dtype=float)
    csum = np.concatenate([[0.0], np.cumsum(v)])
    i = np.arange(1, len(v) + 1)
    start = np.maximum(i - np.maximum(np.asarray(window, dtype=int), 1), 0)
    return (csum[i] - csum[start]) / (i - start)


# ---------------------------------------------------------------------------------------
# The trace
# ---------------------------------------------------------------------------------------
@dataclass
class CycleRecord:
    """One cycle of a traced episode.

    Attributes:
        index: 1-based cycle number in the episode.
        start_s: time of the cycle's start since the first cycle began, s.
        params: the parameters the cycle ran with.
        speed_mps: forward speed over the cycle (None if the simulation went unstable).
        margin_mean_m: mean stability margin over the cycle, m (None likewise).
        fell: the episode ended in a fall (or instability) during this cycle.
    """

    index: int
    start_s: float
    params: GaitParams
    speed_mps: Optional[float]
    margin_mean_m: Optional[float]
    fell: bool


@dataclass
class EpisodeTrace:
    """Everything the report draws about one episode (arrays per physics step).

    Attributes:
        target_speed_mps: V_ref of the episode.
        condition: ``"nominal"`` or ``"randomised"``.
        stability_ref_m: S_ref of the env.
        dt_s: physics time step, s.
        control_period_s: how long each foot target is held, s.
        latency_s: command latency of the episode, s.
        randomization: what the env drew for the episode (empty when nominal).
        t_s: time since the first cycle began, ``(n,)`` s.
        cycle: 1-based cycle number of every step, ``(n,)``.
        forward_m: base travel along the initial heading, ``(n,)`` m.
        margin_m: stability margin, clipped at the env's floor, ``(n,)`` m.
        feet_mm: measured feet, leg frame, ``(n, 4, 3)`` mm.
        planned_mm: planned foot targets, leg frame, ``(n, 4, 3)`` mm.
        contacts: measured foot contact, ``(n, 4)``.
        planned_support: planned support flags, ``(n, 4)``.
        cycles: per-cycle records.
        frames: number of video frames the episode produced.
        chosen_fields: the parameters a policy chose (empty for a fixed gait).
    """

    target_speed_mps: float
    condition: str
    stability_ref_m: float
    dt_s: float
    control_period_s: float
    latency_s: float
    randomization: Dict[str, Any] = field(default_factory=dict)
    t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cycle: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    forward_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    margin_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    feet_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 3)))
    planned_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 3)))
    contacts: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), dtype=bool))
    planned_support: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), dtype=bool))
    cycles: List[CycleRecord] = field(default_factory=list)
    frames: int = 0
    chosen_fields: Tuple[str, ...] = ()

    @property
    def label(self) -> str:
        """Short name, e.g. ``"0.100 m/s, nominal"``."""
        return f"{self.target_speed_mps:.3f} m/s, {self.condition}"

    @property
    def duration_s(self) -> float:
        """Simulated time of the recorded cycles, s."""
        return float(len(self.t_s) * self.dt_s)

    def speed_over_last_cycle(self) -> np.ndarray:
        """Forward speed averaged over a trailing window one period long, ``(n,)`` m/s.

        At the end of every cycle this equals that cycle's speed (what the cost uses); in
        between it moves smoothly, so the video can show it frame by frame.
        """
        if len(self.t_s) == 0:
            return np.zeros(0)
        periods = np.array([c.params.period_s for c in self.cycles])
        window = np.round(periods[self.cycle - 1] / self.dt_s).astype(int)
        velocity = np.diff(self.forward_m, prepend=0.0) / self.dt_s
        return trailing_mean(velocity, window)

    def margin_over_last_cycle(self) -> np.ndarray:
        """Stability margin averaged like :meth:`speed_over_last_cycle`, ``(n,)`` m."""
        if len(self.t_s) == 0:
            return np.zeros(0)
        periods = np.array([c.params.period_s for c in self.cycles])
        window = np.round(periods[self.cycle - 1] / self.dt_s).astype(int)
        return trailing_mean(self.margin_m, window)


def _plain(value: Any) -> Any:
    """Numpy values to JSON-ready Python values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


# Called with (trace, frames of one cycle, index of the cycle's first step in the trace).
FrameSink = Callable[[EpisodeTrace, List[np.ndarray], int], None]


class TraceRecorder:
    """An env stand-in for ``evaluate_params`` that records its first episode.

    Only what ``evaluate_params`` uses is forwarded (``reset``, ``step_params``,
    ``max_cycles``, ``sim``); the wrapped env stays reachable as :attr:`env`.

    Args:
        env: a :class:`~dogzilla_gait.envs.gait_env.DogzillaGaitEnv`.
        condition: label of the world, ``"nominal"`` or ``"randomised"``.
        frame_sink: if given, the traced episode is rendered (``env.record_fps``) and each
            cycle's frames are passed here, then dropped.
        fps: frame rate of the rendering, frames/s.
    """

    def __init__(
        self,
        env: Any,
        condition: str,
        frame_sink: Optional[FrameSink] = None,
        fps: float = 30.0,
    ) -> None:
        self.env = env
        self.condition = condition
        self.frame_sink = frame_sink
        self.fps = float(fps)
        self.trace: Optional[EpisodeTrace] = None
        self._episodes = 0
        self._tracing = False
        self._chunks: Dict[str, List[np.ndarray]] = {}
        self._heading = np.array([1.0, 0.0])
        self._origin = np.zeros(2)

    @property
    def max_cycles(self) -> int:
        """The wrapped env's episode length."""
        return self.env.max_cycles

    @property
    def sim(self) -> Any:
        """The wrapped env's simulation layer."""
        return self.env.sim

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None):
        """Reset the env; the first episode is traced (and rendered if there is a sink)."""
        self._finish()
        self._episodes += 1
        self._tracing = self._episodes == 1
        self.env.record_fps = self.fps if (self._tracing and self.frame_sink) else 0.0
        obs, info = self.env.reset(seed=seed, options=options)
        if self._tracing:
            env = self.env
            draws = info.get("randomization") or {}
            latency = draws.get("latency_s", env.latency_s)
            self.trace = EpisodeTrace(
                target_speed_mps=float(info["target_speed_mps"]),
                condition=self.condition,
                stability_ref_m=float(env.stability_ref_m),
                dt_s=float(env.dt),
                control_period_s=float(env.control_period_s),
                latency_s=float(latency),
                randomization={k: _plain(v) for k, v in draws.items()},
            )
            self._chunks = {k: [] for k in ("forward", "margin", "feet", "planned", "contacts")}
            self._chunks["support"] = []
            state = env.sim.get_state(env.model, env.data)[None]
            yaw = float(env.sim.yaw(state)[0])
            self._heading = np.array([np.cos(yaw), np.sin(yaw)])
            self._origin = env.sim.base_position(state)[0, :2].copy()
        return obs, info

    def step_params(self, params: GaitParams):
        """Run one cycle in the env and record it if this episode is traced."""
        result = self.env.step_params(params)
        if self._tracing and self.trace is not None:
            self._record(params, result[2], result[4])
        return result

    def _record(self, params: GaitParams, terminated: bool, info: Dict[str, Any]) -> None:
        env, trace = self.env, self.trace
        rollout = env.last_rollout
        states, sensors = rollout["state"], rollout["sensordata"]
        n = len(states)
        s = env.sim.unpack(sensors)
        pos = env.sim.base_position(states)
        offset = env.sim.qpos_offset
        quat = states[:, offset + 3 : offset + 7]
        first = sum(len(c) for c in self._chunks["forward"])
        start_s = first * trace.dt_s
        self._chunks["forward"].append((pos[:, :2] - self._origin) @ self._heading)
        margins = env.sim.stability_margins(s)
        self._chunks["margin"].append(np.maximum(np.nan_to_num(margins), env.margin_floor_m))
        self._chunks["feet"].append(feet_in_leg_frame(s["feet"], pos, quat))
        planned, support = planned_leg_targets(params, n, trace.dt_s, trace.control_period_s)
        self._chunks["planned"].append(planned)
        self._chunks["support"].append(info.get("planned_contacts", support))
        self._chunks["contacts"].append(s["contacts"])
        trace.cycles.append(
            CycleRecord(
                index=len(trace.cycles) + 1,
                start_s=start_s,
                params=params,
                speed_mps=info.get("speed_mps"),
                margin_mean_m=info.get("margin_mean_m"),
                fell=bool(terminated),
            )
        )
        self._flush()
        if self.frame_sink is not None and env.frames:
            frames = list(env.frames)
            env.frames.clear()
            trace.frames += len(frames)
            self.frame_sink(trace, frames, first)

    def _flush(self) -> None:
        """Concatenate the chunks into the trace's arrays (cheap: a few cycles)."""
        trace, c = self.trace, self._chunks
        trace.forward_m = np.concatenate(c["forward"])
        n = len(trace.forward_m)
        trace.t_s = (np.arange(n) + 1) * trace.dt_s
        trace.cycle = np.concatenate(
            [np.full(len(chunk), i + 1) for i, chunk in enumerate(c["forward"])]
        )
        trace.margin_m = np.concatenate(c["margin"])
        trace.feet_mm = np.concatenate(c["feet"])
        trace.planned_mm = np.concatenate(c["planned"])
        trace.contacts = np.concatenate(c["contacts"]).astype(bool)
        trace.planned_support = np.concatenate(c["support"]).astype(bool)

    def _finish(self) -> None:
        self._tracing = False
        self.env.record_fps = 0.0
